import time

import pytest

from ects_cli.timing import stage


def test_stage_adds_to_existing_and_new_keys():
    timings = {"box": 1.0}
    with stage(timings, "box"):
        time.sleep(0.01)
    with stage(timings, "ects"):
        pass
    assert timings["box"] >= 1.01
    assert 0.0 <= timings["ects"] < 0.5


def test_stage_counts_time_of_a_failed_block():
    timings: dict[str, float] = {}
    with pytest.raises(RuntimeError):
        with stage(timings, "polish"):
            time.sleep(0.01)
            raise RuntimeError("x")
    assert timings["polish"] >= 0.01
