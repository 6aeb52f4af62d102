"""The strategy subcommands of the CLI (plan, verify, simulate, render --strategy) and demo_fig17."""

import dataclasses
import json
import math
from pathlib import Path

import pytest

from finemotion.cli.progress import INTERIM_SECONDS
from finemotion.model import Verdict
from finemotion.cli.main import (
    EXIT_INFEASIBLE,
    EXIT_INVALID,
    EXIT_NOT_CERTIFIED,
    EXIT_OK,
    EXIT_TIME_LIMIT,
    build_parser,
    main,
)

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
FIG15 = str(EXAMPLES / "lmt-fig15-history.json")
STICKY = str(EXAMPLES / "infeasible-sticky.json")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def is_png(path: Path) -> bool:
    return path.is_file() and path.stat().st_size > 1000 and path.read_bytes()[:8] == PNG_MAGIC


def table_rows(out: str) -> list:
    """The obligation rows of a printed certificate table: (kind, verdict word such as PROVED)."""
    kinds = {"coverage", "totality", "pre-image", "termination", "recognition"}
    rows = []
    for line in out.splitlines():
        words = line.split()
        if len(words) >= 4 and words[0] in kinds and line.startswith("  ") and not line.startswith("    "):
            rows.append((words[0], words[3]))
    return rows


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """``plan`` on the fig15 task once, with pictures: (exit code, stdout, stderr, strategy, png dir)."""
    d = tmp_path_factory.mktemp("plan")
    out, pngs = d / "fig15.json", d / "png"
    import contextlib
    import io

    o, e = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
        code = main(["plan", FIG15, "-o", str(out), "--png", str(pngs), "--trajectories", "6"])
    return code, o.getvalue(), e.getvalue(), out, pngs


def test_plan_writes_a_certified_strategy(planned):
    code, out, err, path, _ = planned
    assert code == EXIT_OK, err
    strategy = json.loads(path.read_text())
    assert [lv["level"] for lv in strategy["levels"]] == [1]
    assert strategy["levels"][0]["policy"][0]["witness"]["pieces"]
    # The strategy in words, the certificate table, the verdict.
    assert "level 1: the robot is in R^1" in out and "command θ = " in out and "margin" in out
    assert "certificate: CERTIFIED" in out and "result: CERTIFIED" in out
    rows = table_rows(out)
    assert {k for k, _ in rows} == {"coverage", "totality", "pre-image", "termination", "recognition"}
    assert all(v == "PROVED" for _, v in rows)
    # Progress off a terminal: one line per phase, not one per event (a phase that runs long
    # also writes one every INTERIM_SECONDS), the last with the phase's final count.
    lines = [line.split() for line in err.splitlines() if line.startswith("plan: ")]
    phases = [line[1] for line in lines]
    distinct = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
    assert distinct == ["geometry", "projection", "solve", "extract", "witness", "certify", "done"], err
    seconds = float(lines[-1][-2])
    assert len(phases) <= len(distinct) + seconds / INTERIM_SECONDS, err
    last_projection = [line for line in lines if line[1] == "projection"][-1]
    done, total = map(int, last_projection[last_projection.index("s") + 1].split("/"))
    assert done == total == int(last_projection[last_projection.index("directions") + 1]), err


def test_plan_png_one_picture_per_level(planned):
    code, out, _, _, pngs = planned
    assert code == EXIT_OK
    written = sorted(pngs.glob("*.png"))
    assert [p.name for p in written] == ["lmt-fig15-history-level-1.png"]
    assert is_png(written[0]) and f"picture: {written[0]}" in out


def test_plan_infeasible_writes_nothing(capsys, tmp_path):
    out_path = tmp_path / "sticky.json"
    code, out, _ = run(capsys, "plan", STICKY, "-o", out_path)
    assert code == EXIT_INFEASIBLE
    assert "proved infeasible for 1..3 motions" in out
    assert not out_path.exists()


def test_plan_json_and_time_limit(capsys, tmp_path):
    code, out, _ = run(capsys, "-q", "plan", STICKY, "-o", tmp_path / "s.json", "--json")
    assert code == EXIT_INFEASIBLE
    assert json.loads(out)["infeasible_motions"] == [1, 2, 3]
    code, out, _ = run(capsys, "-q", "plan", FIG15, "-o", tmp_path / "t.json", "--time-limit", "1e-6", "--json")
    assert code == EXIT_TIME_LIMIT
    assert json.loads(out)["status"] == "TIMEOUT" and not (tmp_path / "t.json").exists()


def test_plan_no_certify_is_exit_5_and_still_writes(capsys, tmp_path):
    path = tmp_path / "s.json"
    code, out, err = run(capsys, "plan", FIG15, "-o", path, "--no-certify")
    assert code == EXIT_NOT_CERTIFIED
    assert "NOT certified" in out and "NOT certified" in err
    assert json.loads(path.read_text())["levels"]


def test_plan_of_a_strategy_the_checker_does_not_prove_is_exit_5(capsys, tmp_path, monkeypatch):
    import finemotion.core.certify

    real = finemotion.core.certify.check

    def doubtful(task, strategy, **kwargs):
        certificate = real(task, strategy, **kwargs)
        *proved, last = certificate.obligations
        last = dataclasses.replace(last, verdict=Verdict.UNKNOWN, detail="made up for the test")
        return dataclasses.replace(certificate, obligations=(*proved, last), certified=False)

    monkeypatch.setattr(finemotion.core.certify, "check", doubtful)
    path = tmp_path / "s.json"
    code, out, err = run(capsys, "plan", FIG15, "-o", path)
    assert code == EXIT_NOT_CERTIFIED, err
    assert json.loads(path.read_text())["levels"]
    assert "strategy found but NOT certified" in out and "made up for the test" in out
    assert ("termination", "UNKNOWN") in table_rows(out)
    # One check, with replayed counterexamples from the start: nothing is checked again.
    assert "checking again" not in err


def test_strategy_files_are_read_as_the_model_and_written_canonical(planned, tmp_path):
    from finemotion import model
    from finemotion.cli.strategies import read_strategy, write_strategy

    strategy = read_strategy(planned[3])
    assert isinstance(strategy, model.Strategy) and strategy.levels[0].policy[0].witness.pieces
    # Written as protobuf writes it: canonical proto3 JSON, zero-valued fields left out.
    text = planned[3].read_text()
    assert text == json.dumps(strategy.to_dict(), indent=1) + "\n"

    def zeros(node, path=""):
        """Paths of the fields at their default (a list's scalar items, e.g. cell 0, are values)."""
        if isinstance(node, list):
            return (
                [z for i, v in enumerate(node) if isinstance(v, (dict, list)) for z in zeros(v, f"{path}[{i}]")]
                if node
                else [path]
            )
        if isinstance(node, dict):
            return [z for k, v in node.items() for z in zeros(v, f"{path}.{k}")]
        return [path] if node in (0, "", False) and not (isinstance(node, float) and math.copysign(1, node) < 0) else []

    assert zeros(json.loads(text)) == []
    assert zeros({"a": [{"b": 0.0, "c": [0]}], "d": []}) == [".a[0].b", ".d"]  # the check itself sees defaults
    # Reading then writing gives the same file; a dict is written alike.
    copy = tmp_path / "copy.json"
    write_strategy(copy, strategy)
    assert copy.read_text() == text
    write_strategy(copy, json.loads(text))
    assert copy.read_text() == text


def test_verify_the_written_strategy(capsys, planned):
    code, out, err = run(capsys, "verify", FIG15, planned[3])
    assert code == EXIT_OK, err
    rows = table_rows(out)
    assert rows and all(v == "PROVED" for _, v in rows)


def test_verify_a_tampered_strategy_is_not_certified(capsys, planned, tmp_path):
    strategy = json.loads(planned[3].read_text())
    strategy["levels"][0]["policy"][0]["direction"] += math.pi / 2
    path = tmp_path / "rotated.json"
    path.write_text(json.dumps(strategy))
    code, out, _ = run(capsys, "verify", FIG15, path)
    assert code == EXIT_NOT_CERTIFIED
    assert ("pre-image", "PROVED") not in table_rows(out)
    assert any(v in ("REFUTED", "UNKNOWN") for k, v in table_rows(out) if k == "pre-image")
    assert "NOT CERTIFIED" in out


def test_verify_a_hand_written_strategy(capsys, planned, tmp_path):
    """Without cells, witnesses or consistent cells: the untrusted builders add them by default."""
    strategy = json.loads(planned[3].read_text())
    for lv in strategy["levels"]:
        lv.pop("cells", None)
        for pol in lv["policy"]:
            for key in ("witness", "consistentCells", "safeInterval", "margin"):
                pol.pop(key, None)
    path = tmp_path / "hand.json"
    path.write_text(json.dumps(strategy))
    code, out, err = run(capsys, "verify", FIG15, path)
    assert code == EXIT_OK, out + err
    code, out, _ = run(capsys, "verify", FIG15, path, "--no-build-witness")
    assert code == EXIT_NOT_CERTIFIED
    assert ("pre-image", "PROVED") not in table_rows(out)


def test_simulate(capsys, planned):
    code, out, err = run(capsys, "simulate", FIG15, planned[3], "--runs", "150", "--seed", "3")
    assert code == EXIT_OK, err
    assert "success rate  1.0000 (150/150)" in out
    # Progress on stderr (not a terminal here): counts, time, an estimate, the last line complete.
    lines = [ln for ln in err.splitlines() if ln.startswith("simulate: runs: ")]
    assert len(lines) >= 3 and lines[-1].startswith("simulate: runs: 150/150 ("), err
    assert "s left)" in lines[0]
    code, out, err = run(capsys, "simulate", FIG15, planned[3], "--runs", "20", "--json", "--quiet")
    assert code == EXIT_OK and json.loads(out)["success_rate"] == 1.0
    assert "simulate: runs" not in err


def test_render_strategy(capsys, planned, tmp_path):
    png = tmp_path / "r.png"
    code, out, err = run(capsys, "render", FIG15, "-o", png, "--strategy", planned[3], "--trajectories", "3")
    assert code == EXIT_OK, err
    assert is_png(png) and out.strip() == str(png)


def test_invalid_task_is_exit_2(capsys, tmp_path):
    task = json.loads(Path(FIG15).read_text())
    task["uncertainty"]["velocityAngle"] = -1
    path = tmp_path / "bad-task.json"
    path.write_text(json.dumps(task))
    code, _, err = run(capsys, "plan", path, "-o", tmp_path / "s.json")
    assert code == EXIT_INVALID and "velocity" in err.lower()
    assert not (tmp_path / "s.json").exists()
    code, _, err = run(capsys, "plan", FIG15, "-o", tmp_path / "missing-dir" / "s.json")
    assert code == EXIT_INVALID and "does not exist" in err


@pytest.mark.parametrize(
    "text, words",
    [
        ("not json", "not JSON"),
        ("[1, 2]", "JSON object"),
        ('{"levles": []}', "levles"),
        ('{"levels": [{"level": "x"}]}', "strategy.levels[0].level: must be an integer"),
        (
            '{"levels": [{"level": 1, "policy": [{"predicate": {"kind": "PREDICATE_KIND_MAGIC"}}]}]}',
            "strategy.levels[0].policy[0].predicate.kind: unknown PredicateKind",
        ),
        ('{"levels": []}', "at least one level"),
        (
            '{"levels": [{"level": 1, "policy": [{"direction": 1, "observation": [{"exterior": {"points": '
            '[{"x": 0, "y": 0}]}}]}]}]}',
            "at least 3 points",
        ),
        ('{"levels": [{"level": 1, "policy": [{"direction": 1, "consistentCells": [4]}]}]}', "index 4"),
    ],
)
def test_bad_strategy_files_are_exit_2(capsys, tmp_path, text, words):
    path = tmp_path / "bad.json"
    path.write_text(text)
    for command in ("verify", "simulate"):
        code, _, err = run(capsys, command, FIG15, path)
        assert code == EXIT_INVALID and words in err and str(path) in err, err
        assert "Traceback" not in err and err.count("\n") == 1, err
    code, _, err = run(capsys, "render", FIG15, "-o", tmp_path / "x.png", "--strategy", path)
    assert code == EXIT_INVALID and words in err


def test_help_documents_exit_code_5():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, words in (("plan", "NOT certified"), ("verify", "NOT certified"), ("simulate", "run failed")):
        text = sub.choices[name].format_help()
        assert "\n  5  " in text and words in text, name


def test_remote_plan_and_verify_give_the_same_output(capsys, planned, tmp_path):
    from finemotion.service.server import create_server

    server, port = create_server(0)
    try:
        target = f"127.0.0.1:{port}"
        path = tmp_path / "remote.json"
        code, out, err = run(capsys, "plan", FIG15, "-o", path, "--server", target)
        assert code == EXIT_OK, err
        assert json.loads(path.read_text()) == json.loads(planned[3].read_text())
        assert [line for line in out.splitlines() if "command θ" in line] == [
            line for line in planned[1].splitlines() if "command θ" in line
        ]
        code, out, _ = run(capsys, "verify", FIG15, path, "--server", target)
        assert code == EXIT_OK and all(v == "PROVED" for _, v in table_rows(out))
        code, out, _ = run(capsys, "simulate", FIG15, path, "--runs", "30", "--server", target)
        assert code == EXIT_OK and "(30/30)" in out
    finally:
        server.stop(0)


def test_demo_fig17(tmp_path):
    # Plans, certifies and simulates LMT's sensing task end to end: takes ~25-35 s.
    from finemotion.cli.demo import demo_fig17

    result = demo_fig17(tmp_path, runs=60, trajectories=4, stream=False)
    assert result["status"] == "EXACT_SOLUTION" and result["motions"] == 2
    assert result["infeasible_motions"] == [1]
    assert result["certified"] and set(result["verdicts"]) == {"PROVED"}
    assert result["runs"] == 60 and result["success_rate"] == 1.0
    # The second command depends on the sensed side of the hole.
    sides = result["side_commands"]
    assert sides["left"] and sides["right"]
    assert all(math.cos(math.radians(d)) > 0 for d in sides["left"])
    assert all(math.cos(math.radians(d)) < 0 for d in sides["right"])
    assert [Path(p).name for p in result["png"]] == ["fig17-level-2.png", "fig17-level-1.png"]
    assert all(is_png(Path(p)) for p in result["png"])
    # make demo writes one animation of the drawn runs stepping through the levels.
    gif = Path(result["gif"])
    assert gif.name == "fig17.gif" and gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    assert gif.stat().st_size < 2_000_000


def test_ctrl_c_stops_a_plan_as_an_interrupted_command(tmp_path):
    """SIGINT cancels the planner's termination condition: the plan stops at its next
    check and the command ends as an interrupted one (exit 130).  The signal comes
    once the geometry is built, while the projection of 360 directions runs (it
    checks between directions)."""
    import signal
    import subprocess
    import sys
    import time

    from tests.service_helpers import comb_task

    task, out_path = tmp_path / "comb.json", tmp_path / "s.json"
    task.write_text(json.dumps(comb_task(24)))  # far longer to plan than the test waits
    proc = subprocess.Popen(
        [sys.executable, "-m", "finemotion", "plan", str(task), "-o", str(out_path)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        seen = []
        for line in proc.stderr:
            seen.append(line)
            if line.startswith("plan: geometry"):  # planning is under way
                break
        assert seen and seen[-1].startswith("plan: geometry"), "".join(seen)
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert time.monotonic() - t0 < 10.0
    assert "error: interrupted" in err and "Traceback" not in err
    assert not out_path.exists()
