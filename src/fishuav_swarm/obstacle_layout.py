"""Obstacle layouts for SPEC §8.2, written as complete ROS parameter files (``world.obstacles``).

    python -m fishuav_swarm.obstacle_layout forest --count 25 --area 20,-15,60,15 --radius 1.0,2.0 \\
        --z -100,100 --min-gap 3 --keep-clear 0,0,10,12 --keep-clear 80,0,10,5 --seed 3 --out forest.yaml
    python -m fishuav_swarm.obstacle_layout wall --axis x --at 40 --span -20,20 --gap-center 8 --gap 8 \\
        --thickness 1 --z -100,100 --out wall.yaml

``forest``: random vertical cylinders (radius uniform in --radius, the whole disc inside --area), every
pair at least --min-gap apart surface to surface, every one farther than R from each --keep-clear sphere
X,Y,Z,R (e.g. the lattice and the target); drawn from numpy's Generator seeded by --seed (radius, x, y per
try), positions rounded to 1 mm before they are checked. ``wall``: two boxes of the plane ``axis = at``
(thickness centred on it) across --span, leaving the gap [C − gap/2, C + gap/2]. The file starts with a
comment naming the command that made it and loads with ``obstacles_from_config``. Bad flags: a message
naming the flag, exit 2.
"""

from __future__ import annotations

import argparse
import math
import re
import shlex
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import yaml

from fishuav_swarm.core import obstacles as obs

COMMAND = "python -m fishuav_swarm.obstacle_layout"
MAX_TRIES_PER_CYLINDER = 2000


def _numbers(count: int, what: str) -> Callable[[str], tuple[float, ...]]:
    """An argparse type: exactly ``count`` comma-separated finite numbers."""

    def parse(text: str) -> tuple[float, ...]:
        parts = [part.strip() for part in text.split(",")]
        try:
            values = tuple(float(part) for part in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if len(values) != count:
            raise argparse.ArgumentTypeError(f"expected {what} ({count} numbers), got {text!r}")
        if not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
        return values

    return parse


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=COMMAND, description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    forest = commands.add_parser("forest", help="random non-overlapping vertical cylinders")
    forest.add_argument("--count", type=int, default=25, help="number of cylinders (default 25)")
    forest.add_argument("--area", type=_numbers(4, "X0,Y0,X1,Y1"), required=True,
                        help="X0,Y0,X1,Y1: the rectangle that holds every disc (m)")
    forest.add_argument("--radius", type=_numbers(2, "R0,R1"), default=(1.0, 2.0),
                        help="R0,R1: radius range (m, default 1.0,2.0)")
    forest.add_argument("--z", type=_numbers(2, "Z_MIN,Z_MAX"), default=(-100.0, 100.0),
                        help="Z_MIN,Z_MAX of every cylinder (m, default -100,100)")
    forest.add_argument("--min-gap", type=_finite, default=3.0,
                        help="least surface-to-surface distance between two cylinders (m, default 3)")
    forest.add_argument("--keep-clear", type=_numbers(4, "X,Y,Z,R"), action="append", default=[],
                        help="X,Y,Z,R: no cylinder within R of this point (repeatable)")
    forest.add_argument("--seed", type=int, default=3, help="numpy Generator seed (default 3)")
    forest.add_argument("--prefix", default="pillar", help="name prefix (default pillar: pillar_00, ...)")
    forest.add_argument("--out", help="output file (default: stdout)")
    wall = commands.add_parser("wall", help="a wall of two boxes with a gap")
    wall.add_argument("--axis", choices=("x", "y"), required=True,
                      help="the wall is the plane AXIS = AT (it blocks motion along AXIS)")
    wall.add_argument("--at", type=_finite, required=True, help="position of the wall plane (m)")
    wall.add_argument("--span", type=_numbers(2, "A,B"), required=True,
                      help="A,B: extent along the other horizontal axis (m)")
    wall.add_argument("--gap-center", type=_finite, required=True, help="centre of the gap along the span (m)")
    wall.add_argument("--gap", type=_finite, default=8.0, help="width of the gap (m, default 8)")
    wall.add_argument("--thickness", type=_finite, default=1.0, help="thickness, centred on AT (m, default 1)")
    wall.add_argument("--z", type=_numbers(2, "Z_MIN,Z_MAX"), default=(-100.0, 100.0),
                      help="Z_MIN,Z_MAX of the wall (m, default -100,100)")
    wall.add_argument("--prefix", default="wall", help="name prefix (default wall: wall_lo, wall_hi)")
    wall.add_argument("--out", help="output file (default: stdout)")
    return parser


def _mm(value: float) -> float:
    return float(round(value, 3))


def _check_prefix(parser: argparse.ArgumentParser, prefix: str) -> None:
    if not obs.NAME_PATTERN.match(prefix):
        parser.error(f"--prefix: {prefix!r} is not an identifier [A-Za-z][A-Za-z0-9_]*")


def make_forest(parser: argparse.ArgumentParser, args: argparse.Namespace) -> obs.Obstacles:
    """The cylinders of ``forest`` (errors via ``parser.error``, naming the flag)."""
    x0, y0, x1, y1 = args.area
    r0, r1 = args.radius
    z0, z1 = args.z
    if args.count < 1:
        parser.error(f"--count: must be at least 1, got {args.count}")
    if not (0.0 < r0 <= r1):
        parser.error(f"--radius: need 0 < R0 <= R1, got {r0:g},{r1:g}")
    if not (x1 - x0 > 2.0 * r1 and y1 - y0 > 2.0 * r1):
        parser.error(f"--area: {x0:g},{y0:g},{x1:g},{y1:g} must be wider than 2·R1 = {2 * r1:g} m both ways")
    if not z0 < z1:
        parser.error(f"--z: need Z_MIN < Z_MAX, got {z0:g},{z1:g}")
    if args.min_gap < 0.0:
        parser.error(f"--min-gap: must be >= 0, got {args.min_gap:g}")
    for keep in args.keep_clear:
        if keep[3] < 0.0:
            parser.error(f"--keep-clear: R must be >= 0, got {','.join(f'{v:g}' for v in keep)}")
    _check_prefix(parser, args.prefix)
    keep_points = np.array([keep[:3] for keep in args.keep_clear], dtype=float).reshape(-1, 3)
    keep_radii = np.array([keep[3] for keep in args.keep_clear], dtype=float)
    rng = np.random.default_rng(args.seed)
    centers: list[tuple[float, float]] = []
    radii: list[float] = []
    tries = 0
    width = len(str(args.count - 1))
    while len(centers) < args.count:
        if tries >= MAX_TRIES_PER_CYLINDER * args.count:
            parser.error(f"--count: placed only {len(centers)} of {args.count} cylinders in {tries} tries; "
                         "lower --count, --radius or --min-gap, or enlarge --area")
        tries += 1
        radius = _mm(rng.uniform(r0, r1))
        x = _mm(rng.uniform(x0 + radius, x1 - radius))
        y = _mm(rng.uniform(y0 + radius, y1 - radius))
        if any(math.hypot(x - cx, y - cy) - radius - cr < args.min_gap
               for (cx, cy), cr in zip(centers, radii, strict=True)):
            continue
        if len(keep_radii):
            one = obs.cylinder("candidate", (x, y), radius, z0, z1)
            if np.any(obs.signed_distance(keep_points, one)[:, 0] <= keep_radii):
                continue
        centers.append((x, y))
        radii.append(radius)
    return obs.combine(*(obs.cylinder(f"{args.prefix}_{i:0{width}d}", center, radius, z0, z1)
                         for i, (center, radius) in enumerate(zip(centers, radii, strict=True))))


def make_wall(parser: argparse.ArgumentParser, args: argparse.Namespace) -> obs.Obstacles:
    """The two boxes of ``wall`` (errors via ``parser.error``, naming the flag)."""
    a, b = args.span
    z0, z1 = args.z
    if not a < b:
        parser.error(f"--span: need A < B, got {a:g},{b:g}")
    if not args.gap > 0.0:
        parser.error(f"--gap: must be > 0, got {args.gap:g}")
    if not args.thickness > 0.0:
        parser.error(f"--thickness: must be > 0, got {args.thickness:g}")
    if not z0 < z1:
        parser.error(f"--z: need Z_MIN < Z_MAX, got {z0:g},{z1:g}")
    low, high = args.gap_center - 0.5 * args.gap, args.gap_center + 0.5 * args.gap
    if not (a < low and high < b):
        parser.error(f"--gap-center: the gap [{low:g}, {high:g}] must lie inside --span {a:g},{b:g} "
                     "with wall on both sides")
    _check_prefix(parser, args.prefix)
    across = (args.at - 0.5 * args.thickness, args.at + 0.5 * args.thickness)
    boxes = []
    for name, (start, end) in ((f"{args.prefix}_lo", (a, low)), (f"{args.prefix}_hi", (high, b))):
        if args.axis == "x":
            lo, hi = (across[0], start, z0), (across[1], end, z1)
        else:
            lo, hi = (start, across[0], z0), (end, across[1], z1)
        boxes.append(obs.box(name, lo, hi))
    return obs.combine(*boxes)


def _flow(value: object) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_flow(item) for item in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def parameter_file(obstacles: obs.Obstacles, command: str) -> str:
    """A complete ROS parameter file holding ``world.obstacles``, with a header naming ``command``."""
    tree = obs.obstacles_to_config(obstacles)
    lines = [f"# Made by: {command}", f"# SPEC §8.2 obstacles ({len(obstacles)}); world.obstacles of the run config.",
             "/**:", "  ros__parameters:", "    world:", "      obstacles:",
             f"        names: {_flow(tree['names'])}"]
    for name in obstacles.names:
        body = ", ".join(f"{key}: {_flow(value)}" for key, value in tree[name].items())
        lines.append(f"        {name}: {{{body}}}")
    return "\n".join(lines) + "\n"


def _attach_negative_values(argv: list[str]) -> list[str]:
    """``--span -20,20`` -> ``--span=-20,20`` (argparse would take "-20,20" for a flag)."""
    joined: list[str] = []
    for token in argv:
        if (joined and joined[-1].startswith("--") and "=" not in joined[-1] and re.match(r"-\.?\d", token)):
            joined[-1] = f"{joined[-1]}={token}"
        else:
            joined.append(token)
    return joined


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(_attach_negative_values(argv))
    obstacles = make_forest(parser, args) if args.command == "forest" else make_wall(parser, args)
    text = parameter_file(obstacles, f"{COMMAND} {shlex.join(argv)}")
    tree = yaml.safe_load(text)["/**"]["ros__parameters"]["world"]["obstacles"]
    obs.obstacles_from_config(tree)  # what is written loads (the rounding kept every constraint)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    try:
        Path(args.out).write_text(text)
    except OSError as exc:
        parser.error(f"--out: cannot write {args.out}: {exc.strerror}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
