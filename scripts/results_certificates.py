"""Fractions certified and cost of the Hartley-Seo certificate (ects_cli/solvers/certificate.py).

For every sample scene, the shared scenes of ../shared/data where they are here, and for
synthetic tracks (long tracks at 1 px; high noise; narrow
baselines) the ideal-image problems are solved by the pipeline (linear -> box -> ECTS ->
polish, tests/certificate_cases.py) and certified with each form. The certificate's time is
compared with the ECTS method's time of ``triangulate_model`` on the same scene. Writes
docs/certificates.json and prints the Markdown table pasted into docs/certificates.md.

    PYTHONPATH=$PWD python scripts/results_certificates.py
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from certificate_cases import scene_optimum, solve_tracks, synthetic_tracks  # noqa: E402

from ects_cli import triangulate_model  # noqa: E402
from ects_cli.io import load_model  # noqa: E402
from ects_cli.solvers.certificate import CertificateOptions, certify_minima  # noqa: E402

sys.path.insert(0, str(REPO))
from tools.data import shared_data  # noqa: E402

FORMS = ("vertex", "plain", "either")
SCENES = ("vgg_model_house", "vgg_dinosaur", "bundler_balbianello", "balbianello_colmap")
#: the shared scenes beside those (../shared/data; skipped where it is not there)
SHARED_SCENES = ("bundler_lightbender_10cam", "colmap_video_sfm")
SYNTHETIC = {"synthetic 20-50 views, 1 px": [dict(num_views=v, noise_px=1.0) for v in (20, 35, 50)],
             "synthetic 2 views, 5 px": [dict(num_views=2, noise_px=5.0)],
             "synthetic 3 views, 10 px": [dict(num_views=3, noise_px=10.0)],
             "synthetic narrow 2 views, 5 px": [dict(num_views=2, noise_px=5.0, baseline=0.05)],
             "synthetic narrow 3 views, 10 px": [dict(num_views=3, noise_px=10.0, baseline=0.3)]}


def _best_time(fn, repeats=3):
    best, out = np.inf, None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def _row(name, cases, ects_s):
    row = {"scene": name, "tracks": int(sum(c.prob.num_problems for c in cases)),
           "observations": int(sum(c.prob.num_terms for c in cases)), "ects_time_s": ects_s}
    for form in FORMS:
        o = CertificateOptions(form=form)
        secs, results = 0.0, []
        for c in cases:
            s, r = _best_time(lambda: certify_minima(c.prob, c.x, o))
            secs += s
            results.append(r)
        cert = np.concatenate([r.certified for r in results])
        counts: dict[str, int] = {}
        for r in results:
            for k, v in r.counts().items():
                counts[k] = counts.get(k, 0) + v
        row[form] = {"fraction": float(cert.mean()), "time_s": secs, "counts": counts,
                     "exact_lp": int(sum(r.exact_lp.sum() for r in results)),
                     "stages_s": {k: float(sum(r.timings[k] for r in results))
                                  for k in results[0].timings}}
    return row


def main() -> None:
    rows = []
    certify_minima(*(lambda c: (c.prob, c.x))(solve_tracks(*synthetic_tracks(5, 3, 1.0, 0))))  # compile
    for name, path in [(n, REPO / "sample_data" / n) for n in SCENES] + \
            [(n, shared_data() / n) for n in SHARED_SCENES]:
        if not path.exists():
            print(f"{name}: not here (../shared/data), skipped")
            continue
        case = scene_optimum(load_model(path))
        ects = min(triangulate_model(str(path)).report["methods"]["ects"]["time_s"]
                   for _ in range(3))
        rows.append(_row(name, [case], float(ects)))
    for name, kws in SYNTHETIC.items():
        cases = [solve_tracks(*synthetic_tracks(100, seed=21 + i, **kw)) for i, kw in enumerate(kws)]
        rows.append(_row(name, cases, float(sum(c.seconds["ects"] + c.seconds["box"] + c.seconds["polish"]
                                                for c in cases))))
    (REPO / "docs" / "certificates.json").write_text(json.dumps(rows, indent=1) + "\n")
    print("| scene | tracks | vertex | plain | either | not certified (vertex) | certificate s (vertex) | ECTS s | ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        nc = {k: v for k, v in r["vertex"]["counts"].items() if k not in ("checked", "certified")}
        print(f"| {r['scene']} | {r['tracks']} | {r['vertex']['fraction']:.4f} | {r['plain']['fraction']:.4f} "
              f"| {r['either']['fraction']:.4f} | {nc or '-'} | {r['vertex']['time_s']:.4f} "
              f"| {r['ects_time_s']:.4f} | {r['vertex']['time_s'] / r['ects_time_s']:.2f} |")


if __name__ == "__main__":
    main()
