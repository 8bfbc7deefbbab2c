"""workflows.runner: every scene a Workflow on the one runner, with the same flags and the same
fault path."""
from __future__ import annotations

import json

import pytest

from fluid.solver import SPHSolver
from workflows import dam_break, elastic_gate, hydrostatic, runner, sabo_dam
from workflows.cli import build_parser
from workflows.scene import Workflow

SCENES = (hydrostatic, dam_break, elastic_gate, sabo_dam)


@pytest.mark.parametrize("mod", SCENES, ids=lambda m: m.__name__)
def test_every_scene_is_a_workflow_with_the_shared_flags(mod):
    wf = mod.WORKFLOW
    assert isinstance(wf, Workflow) and wf.module == mod.__name__
    args = build_parser(wf).parse_args(["--no-progress", "--checkpoint-every", "0.5", "--dx", "0.01"])
    assert args.no_progress and args.checkpoint_every == 0.5 and args.dx == 0.01
    assert ("--coupling" in build_parser(wf).format_help()) == wf.coupled


def test_an_unexpected_error_mid_run_keeps_the_outputs(tmp_path, monkeypatch, capsys):
    """A fluid-only run whose step raises what no one expected: exit 1, the series kept, the
    summary saying ``failed`` and what was raised."""
    step = SPHSolver.step

    def failing(self, dt=None):
        if self.step_count == 3:
            raise ZeroDivisionError("a bug")
        return step(self, dt)
    monkeypatch.setattr(SPHSolver, "step", failing)
    rc = runner.main(hydrostatic.WORKFLOW, ["--dx", "0.05", "--t-end", "0.1", "--no-progress",
                                            "--set", "output.png=false",
                                            "--output-dir", str(tmp_path)])
    assert rc == 1
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "failed" and "ZeroDivisionError: a bug" in s["error"]
    assert len((tmp_path / "probes.csv").read_text().splitlines()) == 2 + 4   # t = 0 and 3 steps
    assert "a bug" in capsys.readouterr().err


def test_the_cantilever_is_a_workflow_on_the_same_command_line(tmp_path, capsys):
    """The structure-only scene: the shared flags and error path, its own flags and run."""
    from workflows import cantilever
    wf = cantilever.WORKFLOW
    assert isinstance(wf, Workflow) and not wf.fluid and not wf.coupled
    help_ = build_parser(wf).format_help()
    assert "--set" in help_ and "--mode" in help_ and "--coupling" not in help_
    assert runner.main(wf, ["--set", "cantilever.length=-1", "--output-dir", str(tmp_path)]) == 2
    assert "cantilever.length" in capsys.readouterr().err
