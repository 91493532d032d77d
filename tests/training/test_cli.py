"""Command lines from typed dataclasses (:mod:`training.cli`): each field's docstring is its
help, types are parsed and a bad value is named with the flag; the run checks refuse before
creating anything."""

from __future__ import annotations

import dataclasses

import pytest

from training.cli import (
    build_parser,
    check_env_kwargs,
    check_run_dir,
    field_docs,
    make_run_dir,
    module_prog,
    parse_args,
    rounded_budget,
    usage_error,
)


@dataclasses.dataclass
class Toy:
    n_agents: int = 4
    """number of agents"""
    learning_rate: float = 3e-4
    """the step size   of the optimiser,
    over two lines"""
    max_cycles: int | None = None
    """steps per episode (none: the scenario's)"""
    name: str = "run"
    """run name (default: run)"""
    progress: bool = True
    """show a progress bar"""


@dataclasses.dataclass
class Bad:
    sizes: list[int] = dataclasses.field(default_factory=list)
    """not a scalar"""


def test_field_docs_are_the_docstrings_under_the_fields_whitespace_joined():
    assert field_docs(Toy) == {
        "n_agents": "number of agents",
        "learning_rate": "the step size of the optimiser, over two lines",
        "max_cycles": "steps per episode (none: the scenario's)",
        "name": "run name (default: run)",
        "progress": "show a progress bar",
    }


def test_parse_args_fills_the_dataclass_from_dashed_flags():
    assert parse_args(Toy, []) == Toy()
    got = parse_args(
        Toy,
        ["--n-agents", "12", "--learning-rate=1e-3", "--max-cycles", "none", "--no-progress"],
    )
    assert got == Toy(n_agents=12, learning_rate=1e-3, max_cycles=None, progress=False)
    assert parse_args(Toy, ["--max-cycles", "50"]).max_cycles == 50
    assert parse_args(Toy, ["--max-cycles", "null"]).max_cycles is None


@pytest.mark.parametrize(
    "argv, named",
    [
        (["--n-agents", "many"], "argument --n-agents: cannot read 'many' as int"),
        (["--learning-rate", "fast"], "argument --learning-rate: cannot read 'fast' as float"),
        (["--max-cycles", "1.5"], "argument --max-cycles: cannot read '1.5' as int"),
        (["--n-agents", "none"], "argument --n-agents: cannot read 'none' as int"),  # not optional
        (["--seed", "1"], "unrecognized arguments: --seed 1"),
    ],
)
def test_a_bad_value_exits_2_naming_the_flag_and_the_value(argv, named, capsys):
    with pytest.raises(SystemExit) as e:
        parse_args(Toy, argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: python -m ") and named in err


def test_help_states_each_default_once_and_the_usage_line_is_python_m(capsys):
    parser = build_parser(Toy, prog="python -m training.toy")
    text = parser.format_help()
    assert text.startswith("usage: python -m training.toy")
    assert "number of agents (default: 4)" in text
    assert "run name (default: run)" in text and "(default: run) (default: run)" not in text
    assert "(default: None)" not in text  # its help says what none means
    assert "--progress, --no-progress" in text
    assert module_prog("training.train_ppo") == "python -m training.train_ppo"


def test_an_unsupported_field_type_is_named():
    with pytest.raises(TypeError, match=r"field 'sizes' of Bad has unsupported type"):
        build_parser(Bad)


def test_usage_error_prints_the_usage_line_and_exits_2(capsys):
    with pytest.raises(SystemExit) as e:
        usage_error(Toy, "--n-agents must be >= 1, got 0", prog="python -m training.toy")
    assert e.value.code == 2 and str(e.value) == "error: --n-agents must be >= 1, got 0"
    err = capsys.readouterr().err
    assert err.startswith("usage: python -m training.toy")
    assert "python -m training.toy: error: --n-agents must be >= 1, got 0" in err


def test_check_env_kwargs_returns_the_team_size_and_names_a_bad_key_or_value():
    assert check_env_kwargs({"scenario": "uniform", "n_agents": 3, "max_cycles": 5}) == 3
    with pytest.raises(ValueError, match=r"no argument 'n_agent' \(given in --env-kwargs\)"):
        check_env_kwargs({"scenario": "uniform", "n_agent": 3})
    with pytest.raises(ValueError, match=r"no argument 'x' \(given in --extra\); it takes .*"):
        check_env_kwargs({"x": 1}, flag="--extra")
    with pytest.raises(ValueError, match=r"the env rejects its arguments .*n_agents.*0"):
        check_env_kwargs({"scenario": "uniform", "n_agents": 0})


def test_check_run_dir_refuses_before_creating_anything(tmp_path):
    runs = tmp_path / "runs"
    assert check_run_dir(str(runs), "a", overwrite=False) == runs / "a"
    assert not runs.exists()  # nothing created
    for bad in ("", ".", "..", "x/y"):
        with pytest.raises(
            ValueError, match=rf"--run-name must be a plain folder name, got {bad!r}"
        ):
            check_run_dir(str(runs), bad, overwrite=False)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="--runs-dir .* is a file"):
        check_run_dir(str(tmp_path / "file"), "a", overwrite=False)
    run = runs / "a"
    run.mkdir(parents=True)
    assert check_run_dir(str(runs), "a", overwrite=False) == run  # empty: fine
    (run / "model.zip").write_text("m")
    with pytest.raises(ValueError, match="exists; pass --overwrite"):
        check_run_dir(str(runs), "a", overwrite=False)
    assert check_run_dir(str(runs), "a", overwrite=True) == run
    (runs / "f").write_text("x")
    with pytest.raises(ValueError, match="exists and is a file"):
        check_run_dir(str(runs), "f", overwrite=True)


def test_make_run_dir_empties_an_existing_folder_only_with_overwrite(tmp_path):
    run = tmp_path / "r"
    make_run_dir(run, overwrite=False)
    (run / "old").write_text("x")
    make_run_dir(run, overwrite=False)
    assert (run / "old").exists()
    make_run_dir(run, overwrite=True)
    assert run.is_dir() and not any(run.iterdir())


@pytest.mark.parametrize(
    "total, rollout, want", [(1, 128, 128), (128, 128, 128), (129, 128, 256), (1000, 7, 1001)]
)
def test_rounded_budget_is_the_next_multiple_of_the_rollout(total, rollout, want):
    assert rounded_budget(total, rollout) == want
