"""One run: the dataset it trains on is prepared by bench/data; here are its loop,
its evaluation, its stopping rule, its batches, its diagnostics and its record in MLflow."""
