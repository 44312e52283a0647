"""The configs shipped with bearingsim: the source tree's ``configs/*.toml``, installed as the
package ``datagen.configs`` (pyproject.toml's package-dir), so that importlib.resources finds
them alike in an editable install and in one from the wheel."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from .config import ConfigError

CONFIG_PACKAGE = "datagen.configs"


def bundled_config_names() -> list[str]:
    """The names of the configs shipped with bearingsim.

    Returns
    -------
    list of str
        Sorted, without ``.toml`` (``default``, ``generic``, ``paper_er16k``, ...): each is a
        valid `config_path` and ``--config`` value.
    """
    return sorted(
        entry.name.removesuffix(".toml")
        for entry in files(CONFIG_PACKAGE).iterdir()
        if entry.name.endswith(".toml")
    )


def bundled_config(name: str) -> Path:
    """The bundled config `name`, with or without its ``.toml``.

    Returns
    -------
    Path
        The file on disk (setuptools installs a package as a directory, never zipped).

    Raises
    ------
    ConfigError
        No bundled config has that name; the message lists those that exist.
    """
    stem = name.removesuffix(".toml")
    names = bundled_config_names()
    if stem not in names:
        raise ConfigError(
            f"{name!r}: no such file, nor a bundled config of that name ({', '.join(names)})"
        )
    return Path(files(CONFIG_PACKAGE).joinpath(f"{stem}.toml"))


def config_path(text: str) -> Path:
    """The config file a ``--config`` value names.

    Parameters
    ----------
    text : str
        A file path, or the name of a bundled config (``generic`` or ``generic.toml``).

    Returns
    -------
    pathlib.Path
        The file `text` where it exists or where `text` has a folder part (``dir/x.toml``: a
        missing file is then the reader's error), else the bundled config of that name.

    Raises
    ------
    ConfigError
        No such file and no bundled config of that name; the message lists those that exist.
    """
    path = Path(text)
    return path if path.exists() or path.name != text else bundled_config(text)
