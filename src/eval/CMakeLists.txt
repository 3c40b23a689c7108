# fibertune_eval: evaluation runners and metrics.
