# Tests of the training engine (src/train).
