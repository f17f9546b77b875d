"""viewbench: a benchmark harness for semi-supervised viewpoint estimation."""

__version__ = "0.1.0"
