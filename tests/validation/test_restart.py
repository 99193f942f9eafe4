"""A settled bed started again from its saved state does not jump (the restart's bounds,
on a bed small enough for CI; `pancoat validate restart` measures the 1500-tablet bed)."""
import pytest

from factories import TABLET_8MM, scene_toml
from pancoat.core.scene import load_scene
from pancoat.validate_restart import MOVE_BOUND, SPEED_BOUND, restart_figures


@pytest.mark.slow
def test_a_settled_tablet_bed_started_again_with_the_drum_still_does_not_jump(tmp_path):
    """150 tablets settled 1.5 s in a 10 cm drum with Cundall damping 0.3 (then 0.01 s
    without), saved with its checkpoint at the last frame, then 0.1 s from it with the
    drum still (what a [start] from the run's last frame takes): no tablet faster than
    0.02 m/s, none moving more than 1 % of its size.  Without the damping a tablet or two
    keep rocking on their convex faces at the free surface.  From the last frame alone (a
    copy of the file without its checkpoint) the friction springs and the force each
    contact carried are lost: the bed settles again under its weight, which `pancoat
    validate restart` measures; here it must stay well short of a throw."""
    scene = load_scene(scene_toml(material={"density": 1200.0}, particles=TABLET_8MM | {"count": 150},
                                  drum={"diameter": 0.1, "width": 0.04}))
    res = restart_figures(scene, settle=1.5, watch=0.1, workdir=tmp_path, damping=0.3)
    own, frame = res["rows"]
    assert res["settled"]["damping"] == 0.3
    assert own["used_checkpoint"] and not frame["used_checkpoint"]
    assert res["settled"]["contacts"] > 300
    assert own["max_speed"] < SPEED_BOUND and own["over_speed"] == 0, res
    assert own["over_move"] == 0 and own["max_move"] < MOVE_BOUND * res["size"], res
    assert frame["max_speed"] < 2.5 * SPEED_BOUND, res
