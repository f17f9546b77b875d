"""Sweeps: sweep files, cell identity, which cells are claimed or finished, the
executors (local pool, Ray) and seeds added in rounds."""
