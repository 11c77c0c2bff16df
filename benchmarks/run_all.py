"""Run every benchmark in turn and print its figures (`make bench`).

Each script runs in its own process; figures vary with the machine's load, so
compare ratios measured within one run.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = ["precompute_speed.py", "glsl_speed.py", "render_cost.py", "light_sampling_noise.py", "scene_fit_gain.py",
           "taylor_centring.py"]


def main() -> int:
    failed = []
    for name in SCRIPTS:
        path = HERE / name
        if not path.is_file():
            continue
        print(f"\n=== {name} ===", flush=True)
        if subprocess.run([sys.executable, str(path)], cwd=HERE.parent).returncode != 0:
            failed.append(name)
    if failed:
        print(f"\nfailed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
