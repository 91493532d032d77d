"""Hardening round 3 (issue 27): the training CLIs refuse bad numbers up front, naming the
argument, and leave no run folder."""

from __future__ import annotations

import pytest

pytest.importorskip(
    "stable_baselines3", reason="training needs stable-baselines3 (the train extra)"
)


# -- 12. train_ppo's float settings --------------------------------------------------------
@pytest.mark.parametrize(
    "flag, value",
    [
        ("--ent-coef", "nan"),
        ("--ent-coef", "-0.1"),
        ("--max-grad-norm", "inf"),
        ("--max-grad-norm", "0"),
        ("--gae-lambda", "nan"),
        ("--gae-lambda", "1.5"),
        ("--vf-coef", "inf"),
        ("--log-std-init", "nan"),
        ("--log-std-init", "-inf"),
        ("--learning-rate", "nan"),
        ("--learning-rate", "-1"),
        ("--clip-range", "-1"),
        ("--clip-range", "nan"),
        ("--gamma", "nan"),
    ],
)
def test_train_ppo_bad_numbers_are_named_and_leave_no_folder(tmp_path, flag, value):
    from training.train_ppo import main

    runs = tmp_path / "runs"
    with pytest.raises(SystemExit) as err:
        main([f"{flag}={value}", f"--runs-dir={runs}", "--no-progress", "--no-tensorboard"])
    assert f"{flag} must be" in str(err.value) and value in str(err.value)
    assert not runs.exists()
