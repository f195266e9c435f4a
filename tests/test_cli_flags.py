"""The flags declared on the options dataclasses (``tasks.flags``): each one complete and
unique, and the dataclass built back from its flags' values is the one they came from."""

from __future__ import annotations

import dataclasses

import pytest

from ects_cli import ResectOptions, SfmOptions, TriangulateOptions
from ects_cli.commands._common import KINDS
from ects_cli.errors import UsageError
from ects_cli.tasks.flags import KINDS as FLAG_KINDS
from ects_cli.tasks.flags import Flag, flag_fields, options_from

OPTIONS = (TriangulateOptions, ResectOptions, SfmOptions)


def test_every_flag_kind_has_a_click_type():
    assert set(KINDS) == set(FLAG_KINDS)
    with pytest.raises(ValueError, match="kind"):
        Flag("help", kind="no such kind")


@pytest.mark.parametrize("cls", OPTIONS, ids=lambda c: c.__name__)
def test_flags_are_complete_and_unique(cls):
    fields = flag_fields(cls)
    options = [f.option for f in fields.values()]
    assert len(set(options)) == len(options), options
    for name, f in fields.items():
        assert f.flag.help.strip().endswith((".", ")")), (cls.__name__, name)
        assert f.param == name and f.option.startswith("--")
        if f.flag.off is not None:
            assert isinstance(f.default, bool), (cls.__name__, name)


@pytest.mark.parametrize("cls", OPTIONS, ids=lambda c: c.__name__)
def test_options_from_the_defaults_is_the_default(cls):
    values = {}
    for name, f in flag_fields(cls).items():
        values[name] = ",".join(f.default) if f.flag.kind == "names" else f.default
    assert options_from(cls, values) == cls()
    assert options_from(cls, {}) == cls()


def test_options_from_sets_nested_and_also_fields():
    o = options_from(TriangulateOptions, {"objective": "linf", "num_candidates": 3,
                                          "dask_address": "local"})
    assert o.objective == o.ects.objective == "linf"
    assert o.ects.num_gaussian == 3 and o.dask == "local"
    assert dataclasses.replace(o.ects, num_gaussian=8, objective="l2") == TriangulateOptions().ects
    s = options_from(SfmOptions, {"starts": " input , linear", "frame": "gauge"})
    assert s.starts == ("input", "linear") and s.output_frame == "gauge"


@pytest.mark.parametrize("cls", OPTIONS, ids=lambda c: c.__name__)
def test_inlier_threshold_is_checked_once_for_every_task(cls):
    """robust and inlier_threshold are TaskOptions' fields: one check, one message."""
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(UsageError, match="--inlier-threshold: .* is not a positive number"):
            cls(inlier_threshold=bad)
    assert cls(robust=True, inlier_threshold=2.5).robust_stage().threshold_px == 2.5
    assert cls().robust_stage() is None
