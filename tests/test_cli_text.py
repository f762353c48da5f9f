"""What the command line shows: ``omnictrl VERB --help`` gives the default of every option
that has one; ``--dask`` does not flood the terminal with distributed's INFO lines."""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import logging

import pytest

from omnictrl.cli import build_parser, main


def _verbs() -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _shown(default: object) -> str:
    """A default as the command line takes it: 0.05, 5,10,20,40."""
    if isinstance(default, (list, tuple)):
        return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in default)
    return f"{default:g}" if isinstance(default, float) else str(default)


def _help(verb: str, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main([verb, "--help"])
    assert exc.value.code == 0
    return " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize("verb", sorted(_verbs()))
def test_help_shows_every_default(verb, capsys):
    text = _help(verb, capsys)
    checked = 0
    for action in _verbs()[verb]._actions:
        d = action.default
        if isinstance(action, argparse._HelpAction) or d is None or d is False or d is argparse.SUPPRESS:
            continue
        name = action.option_strings[0] if action.option_strings else action.dest
        assert action.help, f"{verb} {name} has no help text"
        if "%(default" in action.help:
            assert "(default: " in text
            continue
        assert f"(default: {_shown(d)})" in text, f"{verb} --help does not show the default of {name} ({_shown(d)})"
        checked += 1
    if verb not in ("params",):
        assert checked > 0


def test_help_defaults_as_typed(capsys):
    mpc = _help("mpc", capsys)
    assert "prediction steps N (default: 20)" in mpc and "control period (s) (default: 0.05)" in mpc
    assert "(default: rti)" in mpc
    sweep = _help("sweep", capsys)
    assert "(default: 5,10,20,40)" in sweep and "(default: 45,60,75)" in sweep
    # Flags and options without a default say what happens instead, with no "(default: None)".
    for verb in _verbs():
        text = _help(verb, capsys)
        assert "(default: None)" not in text and "(default: False)" not in text
        assert "(default " not in text  # no hand-written default left beside the shown one


class _FakeCluster:
    """Stands in for dask's LocalCluster: logs what a real one logs at start, no processes."""

    def __init__(self, **kw) -> None:
        logging.getLogger("distributed.scheduler").info("State start")
        self.pool = cf.ThreadPoolExecutor(1)

    def close(self) -> None:
        logging.getLogger("distributed.scheduler").info("Closing scheduler")
        self.pool.shutdown()


class _FakeClient:
    def __init__(self, cluster: _FakeCluster) -> None:
        self.cluster = cluster

    def get_executor(self) -> cf.Executor:
        return self.cluster.pool

    def close(self) -> None:
        pass


@pytest.mark.parametrize("verbose", [False, True])
def test_dask_sweep_is_quiet_unless_verbose(verbose, tmp_path, monkeypatch, caplog):
    import dask.distributed as distributed  # a test dependency: installed by the test extra
    monkeypatch.setattr(distributed, "LocalCluster", _FakeCluster)
    monkeypatch.setattr(distributed, "Client", _FakeClient)
    lg = logging.getLogger("distributed")
    monkeypatch.setattr(lg, "propagate", True)  # distributed may cut its loggers off the root
    monkeypatch.setattr(lg, "level", lg.level)  # restored after the test
    argv = ["-v"] * verbose + ["sweep", "--dask", "--bandwidth", "20", "--phase-margin", "60", "--T", "0.1", "--out", str(tmp_path)]
    with caplog.at_level(logging.DEBUG):
        main(argv)
    lines = [r.getMessage() for r in caplog.records if r.name.startswith("distributed")]
    assert lines == (["State start", "Closing scheduler"] if verbose else [])
