"""The Python host loop (the UDP path's period): what it hands the backend each period."""

import numpy as np

from cls_env.gearing import Gearing
from cls_env.host import ClsHost, HostSettings
from cls_env.period import CMD
from hardware.emulator import EmulatorBackend
from hardware.params import EmulatorConfig, default_gravity_table


class _Recording(EmulatorBackend):
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.seen = []

    def exchange(self, commands, hand_torque_Nm=0.0):
        self.seen.append(commands)
        return super().exchange(commands, hand_torque_Nm)


def test_the_same_commands_object_while_the_commands_do_not_change_and_a_new_one_when_they_do():
    """Reusing the object lets the backend skip validation and conversion (its cache is keyed
    on identity); every object must still hold exactly this period's command vector."""
    cfg = EmulatorConfig()
    be = _Recording(cfg, np.random.default_rng(0))
    host = ClsHost(
        be, Gearing.from_geometry(cfg.lever.frp_radius_m), HostSettings(cfg.profile),
        *default_gravity_table(cfg.profile.travel_mm),
    )  # fmt: skip
    host.reset(seed=0)
    vectors = []
    for k in range(3000):
        ftr = 1000 <= k < 1400  # releases the spring: trim and move-back change
        host.step_vector(ftr, False, False, False, 3.0 if k > 200 else 0.0)
        vectors.append(host.command_vector.copy())
    for c, v in zip(be.seen, vectors, strict=True):
        assert (c.friction_setting, c.damping_numerator, c.damping_denominator, c.scale_percent) == (
            v[CMD.FRICTION], v[CMD.NUM], v[CMD.DEN], v[CMD.SCALE],
        )  # fmt: skip
        assert (c.force_offset_Nm, c.trim_rad, c.move_back) == (
            v[CMD.OFFSET_NM],
            v[CMD.TRIM_RAD],
            v[CMD.BP] > 0,
        )
    same = [a is b for a, b in zip(be.seen, be.seen[1:], strict=False)]
    changed = [not np.array_equal(a, b) for a, b in zip(vectors, vectors[1:], strict=False)]
    assert all(s != ch for s, ch in zip(same, changed, strict=True))  # reused exactly when unchanged
    assert any(changed) and sum(same) > 1000
