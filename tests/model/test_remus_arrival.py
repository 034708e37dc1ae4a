"""Model tier: REMUS 100's `tuned` arrives on its track without losing it (issue 12).

The proving seed 7312 lost two of 200 perturbed vehicles by the campaign's rule (|ξ̃| growing
more than 0.5 m after first coming within 0.5 m): cases 147 and 177, fins saturated in yaw for
124 s and 199 s while the vehicle turned onto the circle, |ξ̃| growing back 0.8 m and 1.7 m.
The vehicle fell behind a virtual reference that turned faster than its fins could follow, and
the closing leg's last 5 s ramp turned onto the circle at 0.12 rad/s where the fins give about
0.07 (docs/controller.md, "REMUS 100"). Tuning seed 4242's case 42 is the same failure with the
restart of the join but a last ramp at the fins' full rate. Each case is one 400 s flight,
about 6 s of CPU."""

from __future__ import annotations

import pytest

from autopilot.vehicle_file import read_vehicle_file
from auv_tools.offline.campaign import LOSS_REGROWTH_M, CampaignOptions, run_campaign, tasks

REMUS = read_vehicle_file("remus100")
OPTIONS = CampaignOptions(vehicle=str(REMUS.file), scenario=str(REMUS.scenario), config=str(REMUS.autopilot),
                          profile_dir=str(REMUS.profiles))
REGROWTH_M = 0.05
"""Largest regrowth of |ξ̃| allowed here: a tenth of the campaign's LOSS_REGROWTH_M, so a
return of the overshoot fails this test well before it loses control by the campaign's rule."""


@pytest.mark.parametrize("seed, index", [(7312, 177), (7312, 147), (4242, 42)])
def test_tuned_remus_arrives_on_the_track_and_stays_there(seed, index):
    """`auv campaign --vehicle remus100 --seed SEED --only INDEX --profile tuned`."""
    row = run_campaign(tasks(["tuned"], seed, [index], OPTIONS), workers=1)[0]
    assert row["converged"] and not row["loss_of_control"], f"{seed}:{index}: {row['loss_reason']}"
    assert row["regrowth_m"] < REGROWTH_M < LOSS_REGROWTH_M, row
    assert row["max_err_last_50s"] < 0.01, row
    assert row["yaw_torque_saturated_s"] < 80.0, row
