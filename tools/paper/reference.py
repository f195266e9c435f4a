"""What CI checks of a reproduction: every part present, and no RMS figure worse than the
committed reference (``docs/results-quick.json``).

On another machine than the reference's (another CPU, or other versions of the numeric
packages) the last digits of every solver move, and an L-infinity method (Bisect-I/II: any
``bisect*`` entry) can stop at another point of its L-infinity-optimal set: its RMS, which
it does not minimise, then differs by percents (a Bisect-II on the outlier-laden Dinosaur:
12.22 against 11.88 px, with the same gamma to 1e-5), and the pose-mode Bisect-I of
resection starts from a DLT rotation (a resection figure moved by 2 % between an Intel and
an AMD machine). So there only the RMS figures of the L2 methods (ECTS, bundle adjustment:
unique optima) are checked, as on the same machine; the L-infinity methods' figures must be
present."""

from __future__ import annotations

from typing import Any

import numpy as np


#: the parts every results JSON must hold
REQUIRED_PARTS = ("table1", "table2", "table3", "table4", "table5", "figure3", "figure4")
#: subtrees that are not our measurements
_NOT_MEASURED = ("paper", "settings", "machine")
#: what must match for every RMS figure of the reference to be checked
#: (``simd``: an older record without it is of another machine, as far as it can tell)
_MACHINE_KEYS = ("cpu", "simd", "numpy", "scipy", "numba", "highspy", "clarabel", "pycolmap")


def same_machine(new: dict, ref: dict) -> bool:
    """The two results come from the same CPU and numeric package versions."""
    a, b = new.get("machine", {}), ref.get("machine", {})
    return all(a.get(k) == b.get(k) for k in _MACHINE_KEYS)


def _linf_method(path: str) -> bool:
    """The figure belongs to an L-infinity method (a ``bisect*`` entry)."""
    return any(part.split("[")[0].startswith("bisect") for part in path.split("/"))


def _row_key(items: list) -> str | None:
    """The field that tells a list's rows apart (what a table varies), if any."""
    for k in ("key", "views", "points", "noise"):
        vals = [it.get(k) if isinstance(it, dict) else None for it in items]
        if all(v is not None for v in vals) and len(set(map(str, vals))) == len(vals):
            return k
    return None


def rms_figures(res: dict) -> dict[str, float]:
    """Every RMS figure of a results JSON, keyed by a path such as
    ``table1/rows[views=10]/ects/rms_px`` (rows are named by what they vary, so a changed
    configuration shows up as a missing path rather than a silent mismatch)."""
    out: dict[str, float] = {}

    def walk(node: Any, path: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                if k in _NOT_MEASURED:
                    continue
                p = f"{path}/{k}" if path else k
                if "rms" in k and isinstance(v, (int, float)) and not isinstance(v, bool):
                    out[p] = float(v)
                else:
                    walk(v, p)
        elif isinstance(node, list):
            k = _row_key(node)
            for i, v in enumerate(node):
                walk(v, f"{path}[{k}={v[k]}]" if k else f"{path}[{i}]")

    for part in REQUIRED_PARTS:
        if part in res:
            walk(res[part], part)
    return out


def check_against_reference(new: dict, ref: dict, rel_tol: float = 1e-6,
                            abs_tol: float = 1e-12) -> list[str]:
    """Problems with ``new`` against the committed ``ref``: a missing part, table or row, a
    failed SfM run, or an RMS figure worse (larger) than the reference by more than
    ``rel_tol`` relative (plus ``abs_tol``). Lower RMS figures pass. On another machine
    (``same_machine``) the L-infinity methods' RMS figures are only required present."""
    problems = [f"missing part {p}" for p in REQUIRED_PARTS if not new.get(p, {}).get("rows")]
    if new.get("table5", {}).get("unavailable"):
        problems.append(f"table5 unavailable: {new['table5']['unavailable']}")
    problems += [f"table5 {r['key']} failed: {r['error']}"
                 for r in new.get("table5", {}).get("rows", []) if "error" in r]
    a, b = rms_figures(new), rms_figures(ref)
    if not b:
        problems.append("the reference holds no RMS figure")
    if not same_machine(new, ref):
        problems += [f"{p}: missing (reference {v:.9g})" for p, v in b.items()
                     if _linf_method(p) and p not in a]
        b = {p: v for p, v in b.items() if not _linf_method(p)}
    for path, v_ref in b.items():
        if path not in a:
            problems.append(f"{path}: missing (reference {v_ref:.9g})")
            continue
        v = a[path]
        if not np.isfinite(v_ref):
            continue
        if not np.isfinite(v) or v > v_ref * (1 + rel_tol) + abs_tol:
            problems.append(f"{path}: {v:.9g} worse than the reference {v_ref:.9g} "
                            f"(relative {(v - v_ref) / v_ref:+.2e}, tolerance {rel_tol:g})")
    return problems
