# fibertune_sim: the embedded MuJoCo pick-place benchmark.
