"""Several attackers, SPEC §8.3: the ``attackers`` parameter tree and the team it describes.

A ROS parameter file holds no list of maps, so the K attackers are named entries (the obstacles' encoding)::

    attackers:
      names: [north, east, west]          # attacker j = the j-th name (topics /attacker, /attacker_1, ...)
      north: {start: [9.0, 40.0, 6.0], speed_ratio: 0.8, tactic: split}
      east: {start: [40.0, 9.0, 6.0]}      # keys left out take the attacker: block's values

Every key of the ``attacker:`` block may be given per entry except ``enabled``; the ``attacker:`` block is
the team's defaults. ``count: K`` (optional) flies only the first K listed entries, so one file can hold a
pool of attackers and a study can sweep K (``--set attackers.count=1,2,3,4``). Without an ``attackers`` tree
the team is the ``attacker:`` block alone (K = 1, the thesis); ``attacker.enabled: false`` is no attacker at
all (K = 0).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from fishuav_dynamics.core.paramspec import ConfigError
from fishuav_swarm.core.named_entries import ENTRY_NAME, check_listed_names, listed_names
from fishuav_swarm.core.params import AttackerParams

CONFIG_PREFIX = "attackers"
NAME_PATTERN = ENTRY_NAME  # an attacker name (a plain ROS parameter segment)
ENTRY_KEYS = tuple(f.name for f in dataclasses.fields(AttackerParams) if f.name != "enabled")
RESERVED = ("names", "count")  # keys of the tree that are not entries
SINGLE_NAME = "attacker"  # the name of the one attacker of an ``attacker:`` block without a team


@dataclasses.dataclass(frozen=True)
class AttackerTeam:
    """The named entries of ``attackers`` (empty: the team is the ``attacker:`` block alone)."""

    names: tuple[str, ...] = ()
    members: tuple[AttackerParams, ...] = ()

    def __len__(self) -> int:
        return len(self.names)

    def resolve(self, base: AttackerParams) -> tuple[tuple[str, ...], tuple[AttackerParams, ...]]:
        """(names, parameters) of the attackers that fly: none if ``base.enabled`` is off, ``base`` alone
        without entries."""
        if not base.enabled:
            return (), ()
        if not self.names:
            return (SINGLE_NAME,), (base,)
        return self.names, self.members


def team_from_config(tree: Mapping[str, Any] | None, base: AttackerParams,
                     prefix: str = CONFIG_PREFIX) -> AttackerTeam:
    """The team of the ``attackers`` tree over the ``attacker:`` block ``base``; ConfigError names the entry.

    ``None`` (no tree) is no team. With ``base.enabled`` an explicit empty ``names`` is K = 0 and refused;
    two entries with the same start are refused (they would fly as one).
    """
    names = listed_names(tree, prefix, "attacker", "start: ...")
    if names is None:
        return AttackerTeam()
    if not names and base.enabled:
        raise ConfigError(f"{prefix}.names", "K = 0 attackers while attacker.enabled is true: list at least one "
                                             "entry, or set attacker.enabled: false for a run without attackers")
    check_listed_names(tree, names, prefix, "attacker", RESERVED)
    count = tree.get("count")
    if count is not None and (isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= len(names)):
        raise ConfigError(f"{prefix}.count", f"{count!r}: the number of listed entries that fly, an integer in "
                                             f"1..{len(names)}")
    base_values = {key: getattr(base, key) for key in ENTRY_KEYS}
    members = []
    for name in names:
        entry = tree.get(name)
        where = f"{prefix}.{name}"
        if entry is None:
            raise ConfigError(where, "listed in names but has no entry")
        if not isinstance(entry, Mapping):
            raise ConfigError(where, f"expected a mapping of attacker keys ({', '.join(ENTRY_KEYS)}), got {entry!r}")
        unknown = sorted(set(entry) - set(ENTRY_KEYS))
        if unknown:
            raise ConfigError(f"{where}.{unknown[0]}", f"unknown attacker key (known: {', '.join(ENTRY_KEYS)})")
        members.append(AttackerParams.from_mapping({**base_values, **entry, "enabled": True}, where))
    starts = [np.asarray(m.start, dtype=float) for m in members]
    for later in range(len(starts)):
        for earlier in range(later):
            if np.array_equal(starts[later], starts[earlier]):
                raise ConfigError(f"{prefix}.{names[later]}.start", f"the same start as {names[earlier]} "
                                  f"({', '.join(f'{v:g}' for v in starts[later])}): two attackers would fly as one")
    flying = len(names) if count is None else count
    return AttackerTeam(names=tuple(names[:flying]), members=tuple(members[:flying]))


def team_to_config(team: AttackerTeam) -> dict[str, Any] | None:
    """The ``attackers`` tree of :func:`team_from_config` (None without a team; round-trips)."""
    if not team.names:
        return None
    tree: dict[str, Any] = {"names": list(team.names)}
    for name, member in zip(team.names, team.members, strict=True):
        tree[name] = {key: (list(getattr(member, key)) if isinstance(getattr(member, key), tuple)
                            else getattr(member, key)) for key in ENTRY_KEYS}
    return tree


def check_starts_clear(names: tuple[str, ...], members: tuple[AttackerParams, ...], uav_starts: np.ndarray,
                       prefix: str = CONFIG_PREFIX) -> None:
    """A team entry may not start within its capture radius of a UAV's start (it would catch it at once)."""
    uav_starts = np.asarray(uav_starts, dtype=float).reshape(-1, 3)
    if uav_starts.shape[0] == 0:
        return
    for name, member in zip(names, members, strict=True):
        distance = np.linalg.norm(uav_starts - np.asarray(member.start, dtype=float), axis=1)
        k = int(np.argmin(distance))
        if distance[k] < member.capture_radius:
            raise ConfigError(f"{prefix}.{name}.start", f"{distance[k]:.3f} m from UAV {k}'s start "
                              f"({', '.join(f'{v:.3f}' for v in uav_starts[k])}): inside the capture radius "
                              f"{member.capture_radius:g} m")
        if not all(math.isfinite(v) for v in member.start):  # from_mapping refuses NaN already; belt and braces
            raise ConfigError(f"{prefix}.{name}.start", "must be finite")
