"""The errors the command line turns into one line and exit status 2 (bad input)."""


class ConfigError(ValueError):
    """A bad configuration value or argument, found before anything is written."""


class RegistryError(KeyError):
    """An unknown or duplicate method, dataset family or plugin."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])
