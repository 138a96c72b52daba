"""Time from command to verified arrival for a 30 µm step, at the controller's default profile.

Runs the real-time simulator (time_scale 1) in-process (``sim://``) and on a pseudo-terminal
(``ocfn stage serve-sim`` in a subprocess, reached as a serial port), and prints a table. The
trapezoidal profile alone takes 2·sqrt(d/a) for a step this short (it never reaches the velocity
limit); the rest is the protocol: the end-of-move message and the position-counter check.

    python benchmarks/stage_step.py [--steps 20]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from stage import open_stage
from stage.units import Z925, move_duration_s

STEP_MM = 0.030


def measure(url: str, steps: int) -> tuple[list[float], float]:
    """Step times (s), and the profile's own duration at the controller's parameters (s)."""
    times = []
    with open_stage(url) as stage:
        velocity, acceleration = stage.velocity_params()
        stage.home()
        stage.move_absolute(5.0)
        for i in range(steps):
            target = 5.0 + (STEP_MM if i % 2 == 0 else 0.0)
            t0 = time.perf_counter()
            got = stage.move_absolute(target)
            times.append(time.perf_counter() - t0)
            assert abs(got - target) < 0.5e-3, (got, target)
    return times, move_duration_s(STEP_MM, velocity, acceleration)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    args = parser.parse_args(argv)
    rows = [("sim:// (in-process)", *measure("sim://", args.steps))]
    with tempfile.TemporaryDirectory() as tmp:
        link = Path(tmp) / "stage"
        proc = subprocess.Popen([sys.executable, "-m", "inspection.cli", "stage", "serve-sim",
                                 "--link", str(link)], stdout=subprocess.PIPE, text=True)
        try:
            proc.stdout.readline()
            rows.append(("pty (serve-sim)", *measure(str(link), args.steps)))
        finally:
            proc.terminate()
            proc.communicate(timeout=5)
    print(f"30 µm step at the default {Z925.velocity_mm_s} mm/s, {Z925.acceleration_mm_s2} mm/s², "
          f"real-time simulator, {args.steps} steps; 'profile' is 2·sqrt(d/a) at the "
          f"controller's own (rounded) parameters")
    print(f"{'transport':<22}{'profile ms':>11}{'best ms':>10}{'median ms':>11}{'worst ms':>10}"
          f"{'median overhead ms':>20}")
    for name, t, profile_s in rows:
        best, med, worst = min(t), statistics.median(t), max(t)
        print(f"{name:<22}{profile_s * 1000:>11.1f}{best * 1000:>10.1f}{med * 1000:>11.1f}"
              f"{worst * 1000:>10.1f}{(med - profile_s) * 1000:>20.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
