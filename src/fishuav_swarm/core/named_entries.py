"""The named-entries encoding of a list of maps in a ROS parameter tree (obstacles SPEC §8.2, attackers §8.3)::

    <prefix>:
      names: [a, b]          # every entry, in order
      a: {...}
      b: {...}

A ROS parameter file holds no list of maps, so each entry is a plain parameter prefix ``<prefix>.<name>``.
Pure core: the checks of the ``names`` list shared by every such tree; every error is a ConfigError.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

from fishuav_dynamics.core.paramspec import ConfigError

ENTRY_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")  # a plain ROS parameter segment (no trailing newline either)


def listed_names(tree: Any, prefix: str, kind: str, entry_form: str) -> Sequence[Any] | None:
    """The ``names`` list of the tree at ``prefix`` (not yet checked, see :func:`check_listed_names`), or None for
    no entries (no tree, or an empty mapping).

    ``kind`` names an entry in the messages ("obstacle"), ``entry_form`` sketches one ("shape: ...").
    """
    if tree is None:
        return None
    if not isinstance(tree, Mapping):
        raise ConfigError(prefix, f"expected a mapping {{names: [...], <name>: {{{entry_form}}}}}, "
                                  f"got {type(tree).__name__} {tree!r}")
    if "names" not in tree:
        if tree:
            raise ConfigError(f"{prefix}.names", f"missing; list every {kind} entry ({', '.join(map(str, tree))})")
        return None
    names = tree["names"]
    if not isinstance(names, (list, tuple)):
        raise ConfigError(f"{prefix}.names", f"expected a list of names, got {type(names).__name__} {names!r}")
    return names


def check_listed_names(tree: Mapping[str, Any], names: Sequence[Any], prefix: str, kind: str,
                       reserved: tuple[str, ...]) -> None:
    """Every name is an :data:`ENTRY_NAME`, not one of the ``reserved`` keys, and listed once; every key of the
    tree but the reserved ones is a listed name."""
    seen: set[str] = set()
    for name in names:
        if not isinstance(name, str) or not ENTRY_NAME.match(name) or name in reserved:
            raise ConfigError(f"{prefix}.names", f"{name!r} is not a valid {kind} name (an identifier "
                                                 f"[A-Za-z][A-Za-z0-9_]*, not {' or '.join(map(repr, reserved))})")
        if name in seen:
            raise ConfigError(f"{prefix}.names", f"{name!r} is listed twice")
        seen.add(name)
    for key in tree:
        if key not in reserved and key not in seen:
            raise ConfigError(f"{prefix}.{key}", "this entry is not listed in names")
