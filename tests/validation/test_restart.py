"""A settled bed started again from its saved state does not jump (the restart's bounds,
on a bed small enough for CI; `pancoat validate restart` measures the 1500-tablet bed)."""
import pytest

from factories import TABLET_8MM, scene_toml
from pancoat.core.scene import load_scene
from pancoat.validate_restart import SPEED_BOUND, restart_figures


@pytest.mark.slow
def test_a_settled_tablet_bed_started_again_with_the_drum_still_does_not_jump(tmp_path):
    """150 tablets settled 0.6 s in a 10 cm drum, then 0.1 s from the checkpoint (what a
    [start] from the run's last frame takes: the bed's own motion, bit for bit) and from
    the last frame alone (a copy of the file without its checkpoint).  Neither start has
    a tablet faster than 0.02 m/s, and from the frame almost every tablet follows the
    bed's own motion to within 1 % of its size: a frame holds no friction springs, so a
    tablet near its friction limit may slip (1 of 150 here, 9 of 1500 in
    `pancoat validate restart`).  Taking the frame's overlaps on the loading line instead
    of at rest threw two tablets out at 0.027 m/s."""
    scene = load_scene(scene_toml(material={"density": 1200.0}, particles=TABLET_8MM | {"count": 150},
                                  drum={"diameter": 0.1, "width": 0.04}))
    res = restart_figures(scene, settle=0.6, watch=0.1, workdir=tmp_path)
    own, frame = res["rows"]
    n = res["settled"]["bodies"]
    assert own["used_checkpoint"] and not frame["used_checkpoint"]
    assert res["settled"]["contacts"] > 300
    # a settled bed: a few tablets rock at its surface by themselves (nothing damps rolling)
    assert own["max_speed"] < SPEED_BOUND and own["over_move"] < 0.05 * n, res
    assert frame["max_speed"] < SPEED_BOUND, res
    assert frame["over_departure"] <= 0.02 * n, res
    assert frame["over_move"] <= own["over_move"] + 0.02 * n, res
