# Filled in by the format's own work.
