# SPDX-License-Identifier: MIT
"""A batch's options: the flags of `facecap clean`, from the command line
or from a TOML file with per-pattern overrides.

The file::

    [options]                  # any option of `facecap clean`, by its flag name
    fast = true
    max-gap = 0.5
    neutral = "anna/neutral.c3d"   # paths are relative to this file

    [[override]]               # the takes whose path in the output tree matches
    pattern = "bob/*"          # fnmatch: * also matches across folders
    neutral = "bob/neutral.c3d"

A take's options: the defaults of `facecap clean`, then [options], then the
flags given on the command line, then each matching [[override]] in order
(the most specific setting wins).
"""

from __future__ import annotations

import argparse
import fnmatch
import os
import sys
from dataclasses import dataclass, field
from pathlib import PurePosixPath
from typing import Any, Dict, List, Mapping, Optional

# The settings that name a file, resolved against the folder of the file that gives them.
PATH_KEYS = ("neutral", "mesh")


def _option_parser() -> argparse.ArgumentParser:
    from ..cli import _add_clean_options, _add_read_options

    p = argparse.ArgumentParser(add_help=False)
    _add_clean_options(p)
    _add_read_options(p)
    return p


def option_actions() -> Dict[str, argparse.Action]:
    """The clean and read options a batch takes, by their argparse dest."""
    return {a.dest: a for a in _option_parser()._actions}


def default_settings() -> Dict[str, Any]:
    """The values of every clean and read option when none is given."""
    return vars(_option_parser().parse_args([]))


def check_value(key: str, value: Any, where: str, base: str = ".") -> Any:
    """`value` of option `key` (flag name, - or _) checked and converted as
    the command line would; a path is resolved against `base`. Raises
    ValueError naming `where` (the file and table) and the key."""
    dest = key.replace("-", "_")
    actions = option_actions()
    if dest not in actions:
        raise ValueError(
            f"{where}: unknown option '{key}'; the options of `facecap clean` are "
            + ", ".join(sorted(a.replace("_", "-") for a in actions))
        )
    action = actions[dest]
    if action.nargs == 0:  # a switch such as --fast
        if not isinstance(value, bool):
            raise ValueError(f"{where}: {key} = {value!r}: expected true or false")
        return value
    if isinstance(value, bool) or isinstance(value, (dict, list)) and dest != "names":
        raise ValueError(f"{where}: {key} = {value!r}: expected a {'number' if action.type else 'string'}")
    text = ",".join(map(str, value)) if isinstance(value, list) else str(value)
    try:
        converted = action.type(text) if action.type else text
    except (argparse.ArgumentTypeError, ValueError) as e:
        raise ValueError(f"{where}: {key} = {value!r}: {e}") from None
    if action.choices is not None and converted not in action.choices:
        raise ValueError(f"{where}: {key} = {value!r}: expected one of {', '.join(map(str, action.choices))}")
    if dest in PATH_KEYS:
        converted = os.path.abspath(os.path.join(base, converted))
    return converted


def check_settings(values: Mapping[str, Any], where: str, base: str = ".") -> Dict[str, Any]:
    """Every value of `values` through `check_value`, keyed by dest."""
    return {k.replace("-", "_"): check_value(k, v, where, base) for k, v in values.items()}


@dataclass
class Override:
    pattern: str
    settings: Dict[str, Any]


@dataclass
class BatchConfig:
    """The settings of all takes, and the overrides of those a pattern matches."""

    settings: Dict[str, Any] = field(default_factory=dict)
    overrides: List[Override] = field(default_factory=list)

    def for_take(self, rel: PurePosixPath, given: Mapping[str, Any]) -> argparse.Namespace:
        """The options of the take at `rel` in the output tree, with the
        command line's `given` flags over this config's [options]."""
        values = {**default_settings(), **self.settings, **given}
        for o in self.overrides:
            if fnmatch.fnmatchcase(rel.as_posix(), o.pattern):
                values.update(o.settings)
        return argparse.Namespace(**values)


def _toml_loads(data: bytes) -> dict:
    if sys.version_info >= (3, 11):
        import tomllib
    else:
        import tomli as tomllib
    return tomllib.loads(data.decode("utf-8"))


def load_config(path: Optional[str]) -> BatchConfig:
    """Read a batch's TOML file (None: no file). Raises ValueError naming
    the file and the key at fault."""
    if path is None:
        return BatchConfig()
    with open(path, "rb") as fh:
        data = fh.read()
    try:
        doc = _toml_loads(data)
    except ValueError as e:  # tomllib.TOMLDecodeError
        raise ValueError(f"--config '{path}': not valid TOML: {e}") from None
    unknown = sorted(set(doc) - {"options", "override"})
    if unknown:
        raise ValueError(f"--config '{path}': unknown table '{unknown[0]}'; expected [options] and [[override]]")
    base = os.path.dirname(os.path.abspath(path))
    options = doc.get("options", {})
    if not isinstance(options, dict):
        raise ValueError(f"--config '{path}': 'options' must be a table, [options]")
    config = BatchConfig(check_settings(options, f"--config '{path}' [options]", base))
    overrides = doc.get("override", [])
    if not isinstance(overrides, list):
        raise ValueError(f"--config '{path}': 'override' must be an array of tables, [[override]]")
    for i, table in enumerate(overrides):
        where = f"--config '{path}' [[override]] {i + 1}"
        if not isinstance(table, dict) or not isinstance(table.get("pattern"), str):
            raise ValueError(
                f"{where}: needs a pattern = \"...\" (fnmatch, against the take's path in the output tree)"
            )
        values = {k: v for k, v in table.items() if k != "pattern"}
        config.overrides.append(Override(table["pattern"], check_settings(values, where, base)))
    return config
