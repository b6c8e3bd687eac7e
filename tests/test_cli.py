"""Every command of the CLI has --json and --config, and --help works for all."""

from __future__ import annotations

import typer

from servoshape.cli import app, main


def _commands(group, prefix=()):
    for name, cmd in group.commands.items():
        path = (*prefix, name)
        if hasattr(cmd, "commands"):
            yield from _commands(cmd, path)
        else:
            yield path, cmd


def _all():
    return list(_commands(typer.main.get_command(app)))


def test_expected_commands_are_registered():
    names = {" ".join(p) for p, _ in _all()}
    for want in (
        "plants",
        "plant show",
        "plant export",
        "simulate",
        "profile",
        "shaper",
        "seek",
        "identify",
        "loopshape",
        "reproduce",
        "compare",
        "sweep",
    ):
        assert want in names


def test_every_command_has_json_and_config():
    for path, cmd in _all():
        opts = {o for p in cmd.params for o in getattr(p, "opts", [])}
        assert "--json" in opts, path
        assert "--config" in opts, path


def test_help_for_every_command(capsys):
    assert main(["--help"]) == 0
    for path, _ in _all():
        assert main([*path, "--help"]) == 0, path
    out = capsys.readouterr().out
    assert "Usage" in out


def test_help_keeps_every_bracketed_word(capsys, monkeypatch):
    """Help texts name plant-file tables ("[seek]", "[uncertainty]"): rendered, not eaten
    as markup."""
    import re

    monkeypatch.setenv("COLUMNS", "400")  # one line per option: no wrapping inside a name
    for path, cmd in _all():
        texts = [getattr(p, "help", None) or "" for p in cmd.params] + [cmd.help or ""]
        words = {w for t in texts for w in re.findall(r"\[[a-z_.]+\]", t)}
        if not words:
            continue
        assert main([*path, "--help"]) == 0, path
        out = capsys.readouterr().out
        missing = sorted(w for w in words if w not in out)
        assert not missing, (path, missing)


def test_seek_cli_uses_the_plants_recommended_horizons(capsys):
    import json

    rc = main(
        [
            "seek",
            "--plant",
            "boettcher2012",
            "--target",
            "10",
            "--settle-band",
            "0.1",
            "--min-time",
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert out["feasible"] is True
    assert out["k_star"] == 10  # the paper's headline figure


def test_loopshape_exports_q_filter_coefficients(tmp_path, capsys):
    import json

    import numpy as np

    args = [
        "loopshape",
        "--band",
        "880",
        "--band",
        "1600",
        "--alpha",
        "0.945",
        "--delay",
        "3",
        "--gain",
        "0.8",
        "--json",
    ]
    assert main([*args, "--out", str(tmp_path / "q.npz")]) == 0
    data = json.loads(capsys.readouterr().out)
    saved = np.load(tmp_path / "q.npz")
    np.testing.assert_allclose(saved["q_num"], data["q_num"], rtol=0, atol=0)
    np.testing.assert_allclose(saved["q_den"], data["q_den"], rtol=0, atol=0)
    assert main([*args, "--out", str(tmp_path / "q.h")]) == 0
    header = (tmp_path / "q.h").read_text()
    assert "int16_t q_num_q" in header
    assert "max quantisation error" in header


def test_simulate_revolutions_rule_and_message_agree(capsys):
    import json
    import re

    from servoshape.cli._simulate import min_revolutions
    from servoshape.plants import get_plant

    least = min_revolutions(get_plant("nss-v1"))
    assert main(["simulate", "nss-v1", "--revolutions", str(least - 1)]) == 2
    err = capsys.readouterr().err
    stated = int(re.search(r"--revolutions must be >= (\d+)", err).group(1))
    assert stated == least
    # the smallest number the message allows is accepted
    assert main(["simulate", "nss-v1", "--revolutions", str(stated), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["plant"] == "nss-v1"


def test_simulate_size_is_checked_before_allocating(capsys):
    assert main(["simulate", "nss-v1", "--revolutions", str(10**9)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --revolutions: PES samples per case would be 4.4e+11")
    assert "SERVOSHAPE_SAMPLES" in err
