"""Method plugins. Each file defines one method and is named in bench.registry.METHODS."""
