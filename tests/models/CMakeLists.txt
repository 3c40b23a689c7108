# Tests of src/models.
