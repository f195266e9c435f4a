#!/usr/bin/env python
"""Reproduce the paper's section 5 (Tables 1 to 5, Figures 1 to 4) on this machine.

One run measures every table and figure that our data allows and writes, into ``--out``:

* ``results.json`` (``results-quick.json`` with ``--quick``): every number, with the
  machine, the command, the date and the package versions;
* ``results.md`` (``results-quick.md``): the tables with the paper's figure beside ours in
  each cell, the figures, and where we disagree with the paper; every number in it is read
  from the JSON (``--render-only`` re-renders the page and figures from a JSON file);
* ``figures/figure{1,2,3,4}_*.png``: RMS against the number of views (triangulation), the
  number of points (resection) and the noise level (both), Bisect-I and ECTS, both RMS
  statistics.

What is run (``ects_cli`` APIs only; the methods are the product's, not re-implemented;
ECTS triangulates with ``full_search=True``, the paper's procedure of the box and the tabu
search on every track, not the CLI's default of certifying first):

* Table 1 / Figure 1: ``synthetic.paper_scene`` (section 5.1: points in [-1, 1]^3,
  normalised image points, Gaussian noise 0.01), 1000 points seen by every one of N views;
  ECTS (``tasks.triangulate.run_ects``) and Bisect-I (``tasks.compare.run_bisect``, SOCP,
  tolerance ``--synthetic-bisect-tol`` in normalised image units). From ``--bisect-subset-
  from`` views on, Bisect-I runs on a seeded subset of ``--bisect-subset`` points (ECTS is
  timed again on exactly those points for the speedup; the RMS of both methods is over
  those points).
* Table 2 / Figure 2: synthetic resection, 10 to 1000 points seen by 10 views, projective
  camera (``tools.experiments.resection.synthetic_sizes``, as ``results_resection.py``).
* Table 3: triangulation of Model House and Dinosaur; Notre Dame replaced by a synthetic
  scene of its size (212 views, 27,000 tracks, ``--nd-views-per-track`` views per track).
* Table 4: projective resection of Model House and Dinosaur (``resect_model`` with
  ``compare=('bisect',)``, re-timed as ``results_resection.py`` does).
* Table 5: known-rotation SfM (``tools.experiments.sfm.run_scene``, as ``results_sfm.py``)
  on the Dinosaur subset of the paper's size (``dino_partial``) and the full Dinosaur: ECTS,
  Bisect-II, bundle adjustment.
* Figures 3 and 4: the same synthetic scene (one seed) at noise levels up to 0.01.

Times are medians of ``--repeats`` runs for every method whose first run took under
``tools.experiments.timing.FAST_S`` seconds, one run otherwise; all RMS figures are deterministic for a given
``--seed`` (every random draw is seeded).

The modules: ``tools/paper/`` (``tables`` = the paper's figures from ``paper_tables.json``,
``settings``, ``triangulation`` / ``resection`` / ``sfm`` = the tables, ``figures``,
``page`` + ``disagreements``, ``reference`` = what CI checks) over ``tools/experiments/``.

Usage:
    python scripts/reproduce_paper.py                 # full: docs/results.{md,json}, docs/figures
    python scripts/reproduce_paper.py --quick         # < 5 min: out/reproduce-quick/
    python scripts/reproduce_paper.py --quick --out docs --json-only   # refresh the CI reference
    python scripts/reproduce_paper.py --render-only docs/results.json  # page + figures only
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # ects_cli and tools/ from this checkout

from tools.data import data_dir_with  # noqa: E402
from tools.machine import load_average, machine_info  # noqa: E402
from tools.paper.figures import FIGURE_FILES, make_figures  # noqa: E402
from tools.paper.log import log  # noqa: E402
from tools.paper.page import render_md  # noqa: E402
from tools.paper.reference import REQUIRED_PARTS  # noqa: E402
from tools.paper.resection import figure4, table2, table4  # noqa: E402
from tools.paper.settings import SETTINGS, quick_reduced  # noqa: E402
from tools.paper.sfm import table5  # noqa: E402
from tools.paper.tables import SCENE_DIRS, paper_tables  # noqa: E402
from tools.paper.triangulation import figure3, table1, table3  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the reduced run (< 5 min), for CI")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=None,
                    help="output folder (default: docs; out/reproduce-quick with --quick)")
    ap.add_argument("--data", default=None,
                    help="folder with vgg_model_house and vgg_dinosaur (default ../shared/data, "
                         "else sample_data)")
    ap.add_argument("--synthetic-bisect-tol", type=float, default=1e-5,
                    help="Bisect-I tolerance on the synthetic scenes (normalised units)")
    ap.add_argument("--nd-views-per-track", type=int, default=4,
                    help="views per track of the Notre-Dame-sized synthetic scene")
    ap.add_argument("--bisect-subset", type=int, default=None,
                    help="Table 1: Bisect-I points from --bisect-subset-from views on")
    ap.add_argument("--bisect-subset-from", type=int, default=None)
    ap.add_argument("--only", default=None,
                    help="comma-separated parts to run (table1..table5, figure3, figure4); "
                         "for development, the page needs all")
    ap.add_argument("--json-only", action="store_true", help="write the JSON only")
    ap.add_argument("--render-only", default=None, metavar="JSON",
                    help="re-render the page and figures from this JSON (no computation)")
    args = ap.parse_args(argv)
    raw = argv if argv is not None else sys.argv[1:]

    if args.render_only:
        res = json.loads(Path(args.render_only).read_text())
        out = Path(args.out) if args.out else Path(args.render_only).parent
        write_outputs(res, out, json_too=False)
        return 0

    mode = "quick" if args.quick else "full"
    cfg = json.loads(json.dumps(SETTINGS[mode]))
    if args.bisect_subset is not None:
        cfg["table1"]["bisect_subset"] = args.bisect_subset
    if args.bisect_subset_from is not None:
        cfg["table1"]["bisect_subset_from"] = args.bisect_subset_from
    out = Path(args.out) if args.out else (REPO / "out" / "reproduce-quick" if args.quick
                                           else REPO / "docs")
    data = data_dir_with(SCENE_DIRS.values(), args.data)
    data_label = os.path.relpath(data.resolve(), REPO)
    parts = args.only.split(",") if args.only else ["table1", "table2", "table3", "table4",
                                                    "figure3", "figure4", "table5"]
    from ects_cli.solvers import warm_up

    t_start = time.perf_counter()
    load0 = load_average()[0]
    compile_s = warm_up()
    res: dict[str, Any] = {
        "command": "python scripts/reproduce_paper.py" + ("" if not raw else " " + " ".join(
            shlex.quote(a) for a in raw)),
        "date": _dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
        "machine": machine_info(), "seed": args.seed, "repeats": args.repeats,
        "quick": bool(args.quick), "data": data_label, "compile_s": compile_s,
        "settings": cfg, "settings_full": SETTINGS["full"], "wall_s": {},
        "paper_tables": paper_tables(),
        "quick_reduced": quick_reduced(cfg) if args.quick else None,
    }
    tol = args.synthetic_bisect_tol
    runners = {
        "table1": lambda: table1(cfg["table1"], args.seed, tol, args.repeats),
        "table2": lambda: table2(cfg["table2"], args.seed, args.repeats),
        "table3": lambda: table3(cfg["table3"], data, args.seed, tol, args.repeats,
                                 args.nd_views_per_track),
        "table4": lambda: table4(cfg["table4"], data, args.seed, args.repeats),
        "figure3": lambda: figure3(cfg["figure3"], args.seed, tol),
        "figure4": lambda: figure4(cfg["figure4"], args.seed),
        "table5": lambda: table5(cfg["table5"], data, args.repeats),
    }
    for part in parts:
        t0 = time.perf_counter()
        log(f"{part} ...")
        res[part] = runners[part]()
        res["wall_s"][part] = time.perf_counter() - t0
        log(f"{part} done in {res['wall_s'][part]:.1f} s")
    res["wall_s"]["total"] = time.perf_counter() - t_start
    res["load_average"] = [load0, load_average()[0]]
    write_outputs(res, out, json_too=True, json_only=args.json_only)
    log(f"total {res['wall_s']['total']:.1f} s; wrote {out}")
    return 0


def write_outputs(res: dict, out: Path, json_too: bool, json_only: bool = False) -> None:
    from ects_cli.report.jsonio import jsonable

    out.mkdir(parents=True, exist_ok=True)
    quick = res["quick"]
    res["json_name"] = "results-quick.json" if quick else "results.json"
    md_name = "results-quick.md" if quick else "results.md"
    figs = not json_only and all(k in res for k in ("table1", "table2", "figure3", "figure4"))
    if figs:
        res["figure_dir_rel"] = "figures-quick" if quick else "figures"
        res["figures"] = dict(FIGURE_FILES)
    if json_too:  # first: a failing plot or page must not lose the measurements
        (out / res["json_name"]).write_text(json.dumps(jsonable(res), indent=1,
                                                       allow_nan=True) + "\n")
    if figs:
        make_figures(res, out / res["figure_dir_rel"])
    if not json_only and all(k in res for k in REQUIRED_PARTS):
        (out / md_name).write_text(render_md(res))


if __name__ == "__main__":
    sys.exit(main())
