"""The dataset module: mesh sources, renderer, splits and the content-addressed cache."""
