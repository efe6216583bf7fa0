"""The command line: --version, help text on every option, the scene names listed, one-line errors (exit 2)."""

import argparse

import pytest

from tls_registration import __version__, cli


def _parser():
    seen = {}
    orig = argparse.ArgumentParser.parse_args

    def grab(self, *a, **k):
        seen["p"] = self
        raise SystemExit(0)

    argparse.ArgumentParser.parse_args = grab
    try:
        with pytest.raises(SystemExit):
            cli.main(["--help"])
    finally:
        argparse.ArgumentParser.parse_args = orig
    return seen["p"]


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"tls-registration {__version__}"


def test_every_option_of_every_command_has_help():
    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert {"process", "run", "simulate", "evaluate", "ingest-files", "export", "demo", "config"} <= set(sub.choices)
    missing = [
        f"{name} {a.option_strings or a.dest}" for name, sp in sub.choices.items() for a in sp._actions if not a.help
    ]
    assert not missing, missing


def test_simulate_help_lists_the_scenes(capsys):
    from tls_registration.sim.scenes import list_scenes

    with pytest.raises(SystemExit):
        cli.main(["simulate", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert all(n in out for n in list_scenes())


def test_unknown_scene_is_a_one_line_error(tmp_path, capsys):
    assert cli.main(["simulate", "--scene", "nope", "--out", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown scene 'nope'" in err[0] and "two_rooms" in err[0]


def test_export_of_an_unknown_format_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["export", str(tmp_path), "--to", "dxf"])
    assert e.value.code == 2
    assert "invalid choice: 'dxf'" in capsys.readouterr().err
