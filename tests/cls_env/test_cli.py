"""The cls-env command line: the default job, demo, and the subcommand list."""

import json

from cls_env.cli import build_parser, main


def test_default_job_flies_the_vertical_manoeuvre_with_the_ocm_pilot(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "vertical" in out and "ocm" in out
    assert "spec conformance" in out and "PASS" in out and "vibration 5-50 Hz" in out


def test_demo_json_reports_every_phase_with_small_force_error(capsys):
    assert main(["demo", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [p["phase"] for p in d["phases"]][0].startswith("initialise")
    pull = d["phases"][1]
    assert pull["lever_mm"] > 10.0  # 12 N against 8 N preload + 0.17 N/mm
    for p in d["phases"]:
        if p["mean_abs_force_error_N"] is not None:
            assert p["mean_abs_force_error_N"] <= 0.5


def test_every_subcommand_is_registered():
    text = build_parser().format_help()
    for cmd in ("demo", "fly", "spec", "serve", "identify", "bench-loop", "qualify", "tune"):
        assert cmd in text, cmd


def test_a_link_that_cannot_be_used_is_one_line_and_exit_2(capsys):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a port nothing answers on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        rc = main(["fly", "--backend", "udp", "--port", str(port), "--pilot", "sweep"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("cls-env fly: error:"), err
    assert "Message Identifier" in err[0]  # says what to check
