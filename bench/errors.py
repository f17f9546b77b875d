"""The errors the command line turns into one line and exit status 2 (bad input)."""


class ConfigError(ValueError):
    """A bad configuration value or argument, found before anything is written."""


# A name that becomes a file or folder name, or a value in an MLflow query: letters,
# digits, "_", "-" and "." (not first), so it can name no other folder and needs no quoting.
NAME_ALPHABET = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-."
NAME_MAX = 100


def check_name(what: str, name: str) -> str:
    """``name`` if it is a safe name, else a ConfigError saying what it is for."""
    if not name or len(name) > NAME_MAX or name[0] == "." \
            or any(c not in NAME_ALPHABET for c in name):
        raise ConfigError(f"{what} must be 1-{NAME_MAX} letters, digits, '_', '-' or '.' "
                          f"(not first), got {name!r}")
    return name


# Optional dependencies and the extra of viewbench that installs each.
EXTRAS = {"jax": "jax", "jaxlib": "jax", "flax": "jax", "optax": "jax", "ray": "ray"}


def missing_extra(err: ModuleNotFoundError, what: str) -> ConfigError:
    """The error for a missing optional dependency, naming the extra to install."""
    top = (err.name or "").split(".")[0]
    if top in EXTRAS:
        return ConfigError(f"{what} needs {top}, which is not installed: pip install "
                           f"'viewbench[{EXTRAS[top]}]'")
    return ConfigError(f"{what} cannot be imported: {err}")


class RegistryError(KeyError):
    """An unknown or duplicate method, dataset family or plugin."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


def where(err: BaseException) -> str:
    """Where ``err`` was raised: the innermost frame, as 'file:line in function'."""
    import traceback
    from pathlib import Path

    frames = traceback.extract_tb(err.__traceback__)
    if not frames:
        return "unknown place"
    frame = frames[-1]
    path = Path(frame.filename)
    try:
        path = path.resolve().relative_to(Path.cwd())
    except ValueError:
        pass
    return f"{path}:{frame.lineno} in {frame.name}"


def failure(err: BaseException) -> str:
    """One line for a crash (not bad input): what it was and where it happened."""
    return f"{type(err).__name__}: {err} (at {where(err)})"
