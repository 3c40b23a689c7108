# Tests of src/models.

# The RADIO teacher, the SentencePiece tokenizer and the pi0.5 prompt.
fibertune_add_test(NAME teacher_test LABEL unit
  SOURCES radio_test.cpp teacher_test.cpp tokenizer_test.cpp pi05_prompt_test.cpp
  LIBS fibertune_models)
target_precompile_headers(teacher_test REUSE_FROM fibertune_ml)

fibertune_add_test(NAME teacher_slow_test LABEL slow
  SOURCES radio_l_test.cpp
  LIBS fibertune_models)
target_precompile_headers(teacher_slow_test REUSE_FROM fibertune_ml)

# pi0.5: blocks in tests/nn; here parity against the reference dump, behaviour, checkpoints and
# a short overfitting run on the tiny twin.
fibertune_add_test(NAME pi05_test LABEL unit
  SOURCES pi05_parity_test.cpp pi05_test.cpp pi05_weights_test.cpp pi05_train_test.cpp
  LIBS fibertune_models)
target_precompile_headers(pi05_test REUSE_FROM fibertune_ml)

# PolicyModel over pi0.5 on the tiny config, and core/assets.h.
fibertune_add_test(NAME policy_test LABEL unit
  SOURCES policy_test.cpp
  LIBS fibertune_models)
target_precompile_headers(policy_test REUSE_FROM fibertune_ml)

fibertune_add_test(NAME model_cli_test LABEL unit
  SOURCES model_cli_test.cpp
  LIBS fibertune_ml)
target_precompile_headers(model_cli_test REUSE_FROM fibertune_ml)
add_dependencies(model_cli_test fibertune)

fibertune_add_test(NAME pi05_slow_test LABEL slow
  SOURCES pi05_slow_test.cpp
  LIBS fibertune_models fibertune_train)
target_precompile_headers(pi05_slow_test REUSE_FROM fibertune_ml)
add_dependencies(pi05_slow_test fibertune)  # the full-size export runs `fibertune export`
