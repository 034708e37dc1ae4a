"""StateInput.classify takes a frame's vectors in whatever form they come: float64 arrays as they
are, anything else converted; the verdict and the quaternion used are the same either way."""

from __future__ import annotations

import numpy as np

from autopilot.frames import StateFrame
from autopilot.vehicle.state_input import StateInput, Verdict, checked_state

FORMS = {
    "float64": lambda v: np.array(v, dtype=np.float64),
    "list": lambda v: [float(x) for x in v],
    "tuple": lambda v: tuple(float(x) for x in v),
    "big-endian": lambda v: np.array(v, dtype=">f8"),
    "metadata": lambda v: np.array(v, dtype=np.dtype(np.float64, metadata={"unit": "si"})),
    "strided": lambda v: np.repeat(np.asarray(v, dtype=np.float64), 2)[::2],
    "read-only": lambda v: np.frombuffer(np.asarray(v, dtype=np.float64).tobytes()),
}


def test_every_form_of_a_frames_vectors_classifies_as_float64_arrays():
    rng = np.random.default_rng(11)
    StateInput(period=0.01).classify(StateFrame(0, 0, np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3),
                                                np.zeros(3), lockstep=True))
    kernels = len(checked_state.overloads)             # the transports' form, loaded (other tests may add theirs)
    for k in range(200):
        q = rng.normal(size=4)
        q = q / np.linalg.norm(q) * (1.0 + rng.uniform(-2e-3, 2e-3) if k % 3 else 1.0)
        values = rng.normal(size=3), q, rng.normal(size=3), rng.normal(size=3)
        if k % 17 == 0:
            values[2][1] = np.nan
        results = {}
        for name, form in FORMS.items():
            si = StateInput(period=0.01)
            verdict, frame = si.classify(StateFrame(1000 * k, 0, *(form(v) for v in values), lockstep=True))
            results[name] = verdict, None if frame is None else np.asarray(frame.q, dtype=np.float64).tobytes()
        assert all(r == results["float64"] for r in results.values()), (k, results)
        assert results["float64"][0] in (Verdict.ACCEPTED, Verdict.INVALID)
    assert len(checked_state.overloads) == kernels, \
        f"a form of the vectors compiled another checked_state (a stall mid-flight): {checked_state.signatures}"
