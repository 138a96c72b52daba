"""Soak: 1 000 random moves against the simulator with faults injected in about 1 % of frames.

Every move must arrive and be reported correctly: the returned position, the simulator's own
truth (where the stage really is) and the target agree within the driver's tolerance. The
simulator runs 1 000 times faster than real time; the whole soak takes about 8 s here.
"""

from __future__ import annotations

import random
import time

from stage.kdc101 import KDC101
from tests.helpers.stage import make_sim

N_MOVES = 1000
TOL_MM = 0.5e-3


def test_soak_1000_moves_with_faults():
    transport = make_sim(time_scale=1000.0, fault_rate=0.01, seed=2026, noise_um=0.05)
    rng = random.Random(7)
    t0 = time.monotonic()
    with KDC101(transport, url="sim://", reply_timeout_s=0.05, tries=6, margin_s=0.3,
                speedup=1000.0) as stage:
        stage.home()
        failures = []
        position = stage.position()
        for i in range(N_MOVES):
            if rng.random() < 0.5:  # resolution-style steps of 30 µm, or a jump anywhere
                target = min(max(position + rng.choice((-0.03, 0.03)), 0.0), 25.0)
            else:
                target = round(rng.uniform(0.0, 25.0), 4)
            got = stage.move_absolute(target)
            truth = transport.device.true_position_mm()
            if abs(got - target) > TOL_MM or abs(truth - target) > TOL_MM:
                failures.append((i, target, got, truth))
            position = got
    elapsed = time.monotonic() - t0
    log = transport.link.log
    assert failures == []
    assert log.frames > 5 * N_MOVES
    assert 0.005 < log.total / log.frames < 0.02  # about 1 % of frames were hit
    assert set(log.counts) >= {"corrupt_in", "corrupt_out", "drop_in", "drop_out", "delay_out"}
    print(f"soak: {N_MOVES} moves, {log.frames} frames, {log.total} faults {log.counts}, "
          f"{elapsed:.1f} s")
