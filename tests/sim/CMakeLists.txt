# Tests of src/sim.
