"""Write docs/img/lloyd_paper-fig1.gif: a Lloyd episode on the paper's Figure 1 scenario.

python docs/make_readme_gif.py          (needs the render extra: pygame-ce, imageio)
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from baselines import Lloyd  # noqa: E402
from coverage_env import voronoi_coverage_v0  # noqa: E402
from coverage_env.rendering import record_episode  # noqa: E402

OUT = Path(__file__).resolve().parent / "img" / "lloyd_paper-fig1.gif"


def main() -> None:
    env = voronoi_coverage_v0.parallel_env(
        scenario="paper-fig1", render_mode="rgb_array", render_size=200, max_cycles=40
    )
    lloyd = Lloyd()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    record_episode(env, lambda e: lloyd.act(e.agent_views()), OUT, seed=0, fps=12)
    env.close()
    print(f"wrote {OUT} ({OUT.stat().st_size / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()
