"""`skillctl.status_line`, the one line a script prints for a ControllerStatus."""

from __future__ import annotations

import skillctl


def test_a_status_line_names_the_mode_the_skill_and_a_lost_skill():
    pb = skillctl.schema()
    status = pb.ControllerStatus(
        mode=pb.MODE_MINIMAL_INTERVENTION, chosen_skill="wave", misfit=True, lead_s=0.02
    )
    line = skillctl.status_line(status)
    assert line.startswith("minimal_intervention wave (skill lost) | "), line
    status.misfit = False
    assert "skill lost" not in skillctl.status_line(status)
