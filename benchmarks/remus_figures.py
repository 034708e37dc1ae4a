"""The REMUS 100 model's manoeuvring figures (docs/vehicles.md), next to the published model.

    .venv/bin/python benchmarks/remus_figures.py

Each figure is computed twice: with the simulator's plug-in (simulator/remus100.py: four fins,
quaternions, RK4 at 200 Hz) and with tests/model/fossen_remus100.py, a transcription of
Fossen's PythonVehicleSimulator remus100.py (lumped rudder and stern plane, Euler angles,
forward Euler at 5 ms). Calm water, level start at rest unless said otherwise.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "model"))

import fossen_remus100 as fossen  # noqa: E402

from autopilot.geometry import quat_to_euler  # noqa: E402
from simulator.remus100 import Remus100Model, mix  # noqa: E402
from simulator.vehicle import load_vehicle  # noqa: E402

MODEL = Remus100Model(load_vehicle("remus100"))
HZ = 100.0


def ours(command, duration):
    """(t, x) with command(t) -> [δ_r, δ_s, n] through the mixer, held per 10 ms."""
    x = MODEL.state_from(np.zeros(3), [1.0, 0, 0, 0], np.zeros(3), np.zeros(3), np.zeros(3))
    t = np.arange(int(round(duration * HZ)) + 1) / HZ
    out = [x]
    for ti in t[:-1]:
        c = command(ti)
        u = MODEL.limit(mix(c[2], c[0], c[1], 0.0)[0])
        x = MODEL.advance(x, u, np.zeros(3), 1.0 / HZ, 2)
        out.append(x)
    return t, np.array(out)


def theirs(command, duration, dt=0.005):
    return fossen.step_response(command, duration, dt)


def steady_turn(delta_r_deg, rpm, duration=300.0):
    """Speed, yaw rate, turning diameter (2 U / r), roll and sideslip after `duration` s."""
    cmd = lambda t: [math.radians(delta_r_deg), 0.0, rpm]  # noqa: E731
    t, x = ours(cmd, duration)
    nu = x[-1, 7:13]
    roll = math.degrees(quat_to_euler(x[-1, 3:7])[0])
    U = math.hypot(nu[0], nu[1])
    T, E, V = theirs(cmd, duration)
    Uf = math.hypot(V[-1, 0], V[-1, 1])
    return ((U, nu[5], 2 * U / nu[5], roll, math.degrees(math.atan2(nu[1], nu[0]))),
            (Uf, V[-1, 5], 2 * Uf / V[-1, 5], math.degrees(E[-1, 3]), math.degrees(math.atan2(V[-1, 1], V[-1, 0]))))


def main() -> int:
    print("straight run at 1525 rpm from rest")
    cmd = lambda t: [0.0, 0.0, 1525.0]  # noqa: E731
    t, x = ours(cmd, 120.0)
    T, E, V = theirs(cmd, 120.0)
    u = x[:, 7]
    print(f"  steady speed   ours {u[-1]:.3f} m/s   published model {V[-1, 0]:.3f} m/s   REMUS 100: 2.5 m/s")
    t90 = t[np.argmax(u >= 0.9 * u[-1])]
    print(f"  90 % of it at  ours {t90:.1f} s")
    for rpm in (915.0, 1525.0):
        for deg in (10.0,):
            a, b = steady_turn(deg, rpm)
            print(f"steady turn, rudder {deg:g}°, {rpm:g} rpm: "
                  f"U {a[0]:.3f} / {b[0]:.3f} m/s, r {math.degrees(a[1]):.2f} / {math.degrees(b[1]):.2f} °/s, "
                  f"diameter {a[2]:.1f} / {b[2]:.1f} m, roll {a[3]:.2f} / {b[3]:.2f}°, "
                  f"sideslip {a[4]:.2f} / {b[4]:.2f}° (ours / published model)")
    print("stern-plane step: 1525 rpm, delta_s = +5° from t = 60 s (at speed)")
    cmd = lambda t: [0.0, math.radians(5.0) if t >= 60.0 else 0.0, 1525.0]  # noqa: E731
    t, x = ours(cmd, 120.0)
    T, E, V = theirs(cmd, 120.0)
    for when in (61.0, 62.0, 65.0, 70.0, 90.0, 120.0):
        i, j = int(round(when / 0.005)), int(round(when * HZ))
        pitch = math.degrees(quat_to_euler(x[j, 3:7])[1])
        print(f"  t = {when:5.1f} s: pitch {pitch:7.2f} / {math.degrees(E[i, 4]):7.2f}°, q {math.degrees(x[j, 11]):6.2f} / "
              f"{math.degrees(V[i, 4]):6.2f} °/s, depth change {x[j, 2] - x[int(60 * HZ), 2]:7.2f} / "
              f"{E[i, 2] - E[int(60 / 0.005), 2]:7.2f} m, w {x[j, 9]:.3f} / {V[i, 2]:.3f} m/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
