# fibertune_serve_protocol: openpi's remote-policy protocol (msgpack-numpy, the websocket
# server and client, the inference batcher), torch-free; fibertune_serve puts a trained
# checkpoint behind it and a served policy behind the evaluation seam. Both need Boost.Beast and
# msgpack-cxx, header-only (Debian: libboost-dev libmsgpack-cxx-dev); without them neither is
# built and `fibertune serve` / `eval --server` say so.
if(NOT FIBERTUNE_MINIMAL)
  find_path(FIBERTUNE_BEAST_INCLUDE boost/beast/websocket.hpp)
  find_path(FIBERTUNE_MSGPACK_INCLUDE msgpack.hpp)
endif()
if(NOT FIBERTUNE_BEAST_INCLUDE OR NOT FIBERTUNE_MSGPACK_INCLUDE)
  fibertune_component_off("serve" "Boost.Beast or msgpack-cxx (Debian: libboost-dev libmsgpack-cxx-dev)")
  return()
endif()
message(STATUS "fibertune: Boost.Beast and msgpack-cxx found (serve is on)")

add_library(fibertune_serve_protocol STATIC
  batcher.cpp
  msgpack_numpy.cpp
  obs_map.cpp
  policy_service.cpp
  websocket_client.cpp
  websocket_server.cpp
)
target_include_directories(fibertune_serve_protocol SYSTEM PRIVATE
  ${FIBERTUNE_BEAST_INCLUDE} ${FIBERTUNE_MSGPACK_INCLUDE})
target_link_libraries(fibertune_serve_protocol PUBLIC fibertune_base Threads::Threads)

add_library(fibertune_serve STATIC
  model_service.cpp
  remote_policy.cpp
)
target_link_libraries(fibertune_serve PUBLIC fibertune_serve_protocol fibertune_eval)
target_precompile_headers(fibertune_serve REUSE_FROM fibertune_ml)
