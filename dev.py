#!/usr/bin/env python3
"""One-command bootstrap: ``python3 dev.py run [ARGS]`` or ``python3 dev.py test [PYTEST ARGS]``.

Creates ``.venv`` when missing, (re)installs the project with its test extras when ``pyproject.toml``
changed, then runs the main job or the whole test suite inside it. Idempotent; needs only Python 3.11.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
PYTHON = VENV / "bin" / "python"
STAMP = VENV / ".fishuav-install-stamp"
EXTRAS = "test"


def _install_key() -> str:
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes())
    digest.update(EXTRAS.encode())
    return digest.hexdigest()


def ensure_venv() -> None:
    """Create the venv and install the project (editable) unless the stamp says it is current."""
    if not PYTHON.exists():
        print("dev.py: creating .venv", flush=True)
        subprocess.check_call([sys.executable, "-m", "venv", str(VENV)])
    key = _install_key()
    if STAMP.exists() and STAMP.read_text() == key:
        return
    print("dev.py: installing fishuav and its dependencies into .venv", flush=True)
    pip = [str(PYTHON), "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.check_call([*pip, "install", "--upgrade", "pip"])
    subprocess.check_call([*pip, "install", "-e", f"{ROOT}[{EXTRAS}]"])
    STAMP.write_text(key)


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in {"run", "test", "setup"}:
        print(__doc__)
        return 2
    ensure_venv()
    command, rest = argv[0], argv[1:]
    if command == "setup":
        return 0
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if command == "run":
        args = rest or ["--n", "27"]
        return subprocess.call([str(PYTHON), "-m", "fishuav_swarm.run", *args], cwd=ROOT, env=env)
    # Compile the numba kernels once before the tests (a fresh checkout has no cache: minutes on a loaded
    # machine), so no test's start-up timeout pays for it; with the cache this takes a second or two.
    warm_up = "from fishuav_swarm.launch.zygote import warm_up; warm_up(every_path=True)"
    if subprocess.call([str(PYTHON), "-c", warm_up], cwd=ROOT, env=env) != 0:
        print("dev.py: the kernel warm-up failed; the tests will say why", flush=True)
    code = subprocess.call([str(PYTHON), "-m", "pytest", *rest], cwd=ROOT, env=env)
    if code == 5:  # pytest: no tests collected (e.g. a -k filter that matched nothing)
        print("dev.py: pytest collected no tests (exit 5), treated as success", flush=True)
        return 0
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
