"""Generate the gallery of the documentation into docs/gallery/ (git-ignored).

    python docs/gen_gallery.py [--force]

The paper's figures come from ``baselines.figures`` (the paper's controllers run in the env),
the episode GIF from the env's ``rgb_array`` rendering. Existing files are kept unless
``--force`` (or unless the code that draws them is newer).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

OUT = ROOT / "docs" / "gallery"


def _stale(path: Path, *sources: Path, force: bool) -> bool:
    if force or not path.exists():
        return True
    return any(s.stat().st_mtime > path.stat().st_mtime for s in sources)


def main(argv: list[str] | None = None) -> int:
    force = "--force" in (argv if argv is not None else sys.argv[1:])
    from baselines import figures
    from baselines.controllers import Tracking
    from coverage_env import voronoi_coverage_v0
    from coverage_env.rendering import record_episode

    OUT.mkdir(parents=True, exist_ok=True)
    lines = []
    for key, spec in figures.FIGURES.items():
        png = OUT / spec.filename
        if _stale(png, Path(figures.__file__), force=force):
            path, r = figures.make_figure(key, str(OUT), seed=0)
            print(f"{key}: {path}  H_V {r.cost[0]:.4g} -> {r.final_cost:.4g}")
        lines += [f"### {spec.title}", "", f"![{spec.title}](gallery/{spec.filename})", ""]
        lines += [spec.caption, ""]
    # included by docs/gallery.md (not a page of its own: no .md suffix)
    (OUT / "figures.inc").write_text("\n".join(lines), encoding="utf-8")

    gif = OUT / "moving_target.gif"
    if _stale(gif, Path(__file__), force=force):
        env = voronoi_coverage_v0.parallel_env(
            scenario="moving-target", render_mode="rgb_array", render_size=200, max_cycles=60
        )
        ctrl = Tracking()
        record_episode(env, lambda e: ctrl.act(e.agent_views()), gif, seed=0, fps=12)
        env.close()
        print(f"{gif} ({gif.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
