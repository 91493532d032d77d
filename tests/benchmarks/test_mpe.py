"""``python -m benchmarks.mpe``: interleaved rounds of the coverage env's parallel step and
MPE2's ``simple_spread`` (when installed), their ratio per round and its median."""

from __future__ import annotations

import importlib.util

import numpy as np

from benchmarks import mpe

HAS_MPE2 = importlib.util.find_spec("mpe2") is not None


def test_rounds__one_pair_per_round_of_cpu_seconds_per_step():
    res = mpe.rounds(n_rounds=2, steps=5)
    assert len(res) == 2
    for cov, other in res:
        assert 0 < cov < 1.0  # seconds per step of a 16-agent step
        assert (other is None) == (not HAS_MPE2)


def test_main__prints_every_round_and_the_median_ratio(capsys):
    mpe.main(["--rounds", "3", "--steps", "4"])
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("round")
    assert len(out) == 1 + 3 + 1
    if HAS_MPE2:
        ratios = [float(line.split()[-1]) for line in out[1:4]]
        assert f"median ratio {np.median(ratios):.4f}" in out[-1]
    else:
        assert "mpe2 is not installed" in out[-1]
