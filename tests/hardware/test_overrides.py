"""Overrides of the emulated CLS by dotted path (``hardware.overrides``) and ``cls-env serve
--cls-set``: every bad override is one ValueError line naming its path, and the server's
emulator gets the overrides on top of the profile it runs, in process or in a child."""

from __future__ import annotations

import logging
import pickle

import pytest

from hardware.backend import Commands
from hardware.cls2sim import codec
from hardware.cls2sim import server as server_mod
from hardware.cls2sim.server import Cls2SimServer, EmulatorFactory, ServerConfig, emulator_factory
from hardware.emulator import EmulatorBackend
from hardware.overrides import apply_overrides, describe_overrides, parse_assignment, parse_assignments
from hardware.params import PROFILES, EmulatorConfig, FaultParams

OK = b"\x01\x00\x00"
E04 = b"\x01\x00\x04"


# ------------------------------------------------------------------- apply_overrides


def test_overrides_set_fields_of_parts_and_leave_the_given_config_alone():
    base = EmulatorConfig()
    cfg = apply_overrides(
        base,
        {
            "faults.force_gain": 1.15,
            "faults.latency_ms": "20",
            "sensor_noise": "false",
            "profile.preload_N": 9,
        },
    )
    assert cfg.faults == FaultParams(force_gain=1.15, latency_ms=20.0)
    assert cfg.sensor_noise is False and cfg.profile.preload_N == 9.0
    assert base == EmulatorConfig()  # frozen, untouched
    assert apply_overrides(base, None) is base and apply_overrides(base, {}) is base


@pytest.mark.parametrize(
    "path, value",
    [
        ("bogus.x", 1),  # unknown part
        ("faults.bogus", 1),  # unknown field
        ("faults", 1),  # a part needs a field
        ("sensor_noise.x", True),  # a plain field has none
        ("faults.force_gain", "abc"),  # wrong type
        ("faults.force_gain", True),  # a bool is not a number
        ("sensor_noise", "maybe"),
        ("rates.loop_hz", 2500.5),  # not an integer
        ("faults.force_gain", 7.0),  # rejected by FaultParams (0.5-2)
        ("faults.latency_ms", -1.0),
        ("feel.reference_mass_kg", float("nan")),
        ("rates.control_hz", 3000),  # rejected by RateParams (must divide loop_hz)
    ],
)
def test_every_bad_override_is_one_value_error_line_naming_its_path(path, value):
    with pytest.raises(ValueError) as exc:
        apply_overrides(EmulatorConfig(), {path: value})
    msg = str(exc.value)
    assert path in msg and "\n" not in msg


def test_an_override_that_makes_no_emulator_is_refused():
    """Each part valid, the whole not: the profile's travel does not fit a short lever."""
    with pytest.raises(ValueError, match="lever.frp_radius_m"):
        apply_overrides(EmulatorConfig(profile=PROFILES["classic"]), {"lever.frp_radius_m": 0.1})


@pytest.mark.parametrize("text", ["faults.force_gain", "=1", "faults.force_gain=", "", 3])
def test_an_assignment_needs_path_equals_value(text):
    with pytest.raises(ValueError, match="PATH=VALUE"):
        parse_assignment(text)


def test_parse_assignments_checks_at_once_and_describes():
    assert parse_assignments(["faults.force_bias_N=1.5", "faults.position_offset_mm=-2"]) == {
        "faults.force_bias_N": 1.5,
        "faults.position_offset_mm": -2,
    }
    assert parse_assignments(None) == {}
    with pytest.raises(ValueError, match="faults.force_gain"):
        parse_assignments(["faults.force_gain=9"])
    assert describe_overrides({"faults.latency_ms": 20}) == "faults.latency_ms=20"
    assert describe_overrides(None) == "none"


# ----------------------------------------------------------------- server factory


def test_the_factory_applies_overrides_on_top_of_the_selected_profile():
    factory = EmulatorFactory({"faults.force_gain": 1.15, "profile.preload_N": 10.0})
    be = factory(PROFILES["nextgen"], 3)
    assert isinstance(be, EmulatorBackend)
    assert be.config.faults.force_gain == 1.15
    assert (
        be.config.profile.preload_N == 10.0 and be.config.profile.travel_mm == PROFILES["nextgen"].travel_mm
    )
    # picklable (run_server_process spawns a child) and the same after the trip
    again = pickle.loads(pickle.dumps(factory))
    assert again == factory and again(PROFILES["nextgen"], 3).config == be.config
    assert emulator_factory(PROFILES["classic"]).config == EmulatorConfig(profile=PROFILES["classic"])


def test_a_server_with_overrides_logs_them_and_keeps_them_across_profile_selects(caplog):
    overrides = {"faults.latency_ms": 3, "lever.frp_radius_m": 0.1}
    srv = Cls2SimServer(
        ServerConfig(port=0, lockstep=True, message_id=False), backend_factory=EmulatorFactory(overrides)
    )
    with caplog.at_level(logging.INFO, logger=server_mod.__name__):
        srv.start()
    try:
        assert (
            "emulated CLS overrides (unit under test): faults.latency_ms=3, lever.frp_radius_m=0.1"
            in caplog.text
        )
        assert srv.backend.latency_periods == 3
        assert srv.handle(codec.pack_profile_select("nextgen")) == OK
        assert srv.backend.config.profile.name == "nextgen" and srv.backend.latency_periods == 3
        # the classic travel (240 mm) does not fit a 0.1 m lever: refused, nothing changed
        assert srv.handle(codec.pack_profile_select("classic")) == E04
        assert srv.backend.config.profile.name == "nextgen"
        assert srv.step().fresh
    finally:
        srv.stop()


def test_the_default_server_logs_no_overrides(caplog):
    srv = Cls2SimServer(ServerConfig(port=0, lockstep=True))
    with caplog.at_level(logging.INFO, logger=server_mod.__name__):
        srv.start()
    srv.stop()
    assert "emulated CLS overrides (unit under test): none" in caplog.text


# -------------------------------------------------------------------- command line


class _NoSocket(Exception):
    pass


@pytest.fixture
def no_socket(monkeypatch):
    """Opening a socket fails the test: errors must come before."""

    def refuse(*args, **kwargs):
        raise _NoSocket("a socket was opened")

    monkeypatch.setattr(server_mod.socket, "socket", refuse)


@pytest.mark.parametrize(
    "args, named",
    [
        (["--cls-set", "bogus.x=1"], "bogus.x"),
        (["--cls-set", "faults.force_gain=1.1", "--cls-set", "faults.force_gain=abc"], "faults.force_gain"),
        (["--cls-set", "faults.latency_ms=5000"], "faults.latency_ms"),
        (["--cls-set", "nonsense"], "nonsense"),
        (["--profile", "classic", "--cls-set", "lever.frp_radius_m=0.1"], "lever.frp_radius_m"),
    ],
)
def test_serve_with_a_bad_cls_set_exits_2_with_one_line(args, named, capsys, no_socket):
    with pytest.raises(SystemExit) as exc:
        server_mod.main(["serve", "--port", "0", *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("cls-env serve: error: ") and named in lines[0]
    assert "Traceback" not in err


def test_serve_runs_the_emulator_with_the_overrides(monkeypatch):
    started = {}

    def serve_forever(self):
        started["backend"] = self.backend
        started["factory"] = self._factory

    monkeypatch.setattr(Cls2SimServer, "serve_forever", serve_forever)
    rc = server_mod.main(
        ["serve", "--port", "0", "--profile", "nextgen", "--cls-set", "faults.force_bias_N=2",
         "--cls-set", "inner_loop.gain_scale=0.5"]
    )  # fmt: skip
    assert rc == 0
    cfg = started["backend"].config
    assert cfg.profile.name == "nextgen"
    assert cfg.faults.force_bias_N == 2.0 and cfg.inner_loop.gain_scale == 0.5
    assert started["factory"] == EmulatorFactory({"faults.force_bias_N": 2, "inner_loop.gain_scale": 0.5})
    # the bias acts: at reset the reading is gravity + 2 N (1 N m at the hinge)
    healthy = EmulatorBackend(EmulatorConfig(profile=PROFILES["nextgen"])).reset()
    assert started["backend"].reset().hinge_torque_Nm == pytest.approx(healthy.hinge_torque_Nm + 1.0)
    assert started["backend"].exchange(Commands()).fresh
