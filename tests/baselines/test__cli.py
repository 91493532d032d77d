"""The conventions every command line shares (baselines._cli, training.cli).

- ``--help`` exits 0 and its usage line reads ``python -m <module>``; no option's help
  states its default twice;
- bad arguments exit with status 2 (usage line and ``error: ...`` on stderr);
- JSON outputs are strict JSON: ``null`` where a value is not finite.
"""

from __future__ import annotations

import importlib
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from baselines._cli import BadArguments, json_safe, to_json, write_json

ROOT = Path(__file__).resolve().parents[2]


def _cli_modules() -> list[str]:
    """Every module of baselines/, training/, benchmarks/ (and the warmup) run as a script."""
    out = ["coverage_env.warmup"]
    for pkg in ("baselines", "training", "benchmarks"):
        for f in sorted((ROOT / pkg).glob("*.py")):
            if 'if __name__ == "__main__":' in f.read_text(encoding="utf-8"):
                out.append(pkg if f.stem == "__main__" else f"{pkg}.{f.stem}")
    return out


CLIS = _cli_modules()


def test_every_cli_found() -> None:
    for name in ("baselines.evaluate", "training.train_ppo", "training.evaluate", "benchmarks"):
        assert name in CLIS


@pytest.mark.parametrize("module", CLIS)
def test_help_names_python_m_and_states_defaults_once(
    module: str, capsys: pytest.CaptureFixture[str]
) -> None:
    mod = importlib.import_module(module if module != "benchmarks" else "benchmarks.__main__")
    with pytest.raises(SystemExit) as exit_:
        mod.main(["--help"])
    assert exit_.value.code in (0, None)
    text = capsys.readouterr().out
    usage = text.lstrip().splitlines()[0]
    assert usage.startswith(f"usage: python -m {module} ") or usage == f"usage: python -m {module}"
    # one help entry per option: from its flag to the next flag at the start of a line
    entries = re.split(r"\n\s{2}(?=-)", text)
    twice = [e.split()[0] for e in entries if len(re.findall(r"\(default[:s]", e)) > 1]
    assert not twice, f"{module}: defaults stated twice in {twice}"


def test_help_of_python_m_main_names_the_module() -> None:
    """Run as ``python -m`` (the dataclass is then defined in ``__main__``)."""
    proc = subprocess.run(
        [sys.executable, "-m", "training.lpac_table", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: python -m training.lpac_table ")


def test_reward_help_lists_every_kind(capsys: pytest.CaptureFixture[str]) -> None:
    from coverage_env.rewards import REWARD_KINDS
    from training import train_ppo

    with pytest.raises(SystemExit):
        train_ppo.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    at = text.index("--reward STR ")  # the entry, not the usage line
    entry = text[at : at + 300]
    for kind in REWARD_KINDS:
        assert kind in entry, kind


def test_overwrite_default_once(capsys: pytest.CaptureFixture[str]) -> None:
    from training import train_ppo

    with pytest.raises(SystemExit):
        train_ppo.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: refuse)" in text
    assert "(default: refuse) (default: False)" not in text


@pytest.mark.parametrize(
    "module,argv",
    [
        ("training.evaluate", ["--model", "x.zip", "--seeds", "0"]),
        ("training.score", ["--model", ""]),
        ("training.imitate", ["--policy", "nope"]),
        ("training.train_ppo", ["--n-agents", "0"]),
    ],
)
def test_bad_arguments_exit_2(
    module: str, argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    mod = importlib.import_module(module)
    with pytest.raises(SystemExit) as exit_:
        mod.main(argv)
    assert exit_.value.code == 2
    assert isinstance(exit_.value, BadArguments)
    err = capsys.readouterr().err
    assert err.startswith(f"usage: python -m {module}") and "error: " in err


def test_baselines_bad_arguments_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    from baselines import evaluate

    assert evaluate.main(["--controllers", "lloid", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: python -m baselines.evaluate")
    assert "python -m baselines.evaluate: error: unknown controller 'lloid'" in err


def test_bad_arguments_exit_status_of_a_process() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "training.lpac_table", "--seeds", "x"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "error:" in proc.stderr


def test_json_null_not_nan(tmp_path: Path) -> None:
    doc = {
        "h": math.nan,
        "inf": -math.inf,
        "np": np.float64("nan"),
        "arr": np.array([1.0, np.nan, np.inf]),
        "i": np.int64(3),
        "nested": [{"x": (1.5, float("nan"))}],
        "path": tmp_path,
        "ok": 0.25,
        "flag": True,
    }
    assert json_safe(doc)["arr"] == [1.0, None, None]
    text = to_json(doc)
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text)
    assert back["h"] is None and back["inf"] is None and back["np"] is None
    assert back["i"] == 3 and back["ok"] == 0.25 and back["flag"] is True
    assert back["nested"] == [{"x": [1.5, None]}]
    assert back["path"] == str(tmp_path)
    path = write_json(tmp_path / "a.json", doc)
    json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"bare {c} in JSON"))
