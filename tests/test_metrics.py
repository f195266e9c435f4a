"""metrics.track_rms on CSR tracks, empty tracks included (a point no image sees)."""

from __future__ import annotations

import numpy as np

from ects_cli.metrics import track_rms


def test_track_rms_with_empty_tracks_anywhere():
    err = np.array([3.0, 4.0, 1.0, 2.0, 2.0])
    # tracks: [3, 4], empty, [1], [2, 2], empty (a trailing empty track starts past the end)
    offsets = np.array([0, 2, 2, 3, 5, 5])
    rms = track_rms(err, offsets)
    assert np.allclose(rms, [np.sqrt(12.5), 0.0, 1.0, 2.0, 0.0], rtol=0, atol=1e-15)


def test_track_rms_no_observation_at_all():
    assert np.array_equal(track_rms(np.zeros(0), np.array([0, 0, 0])), [0.0, 0.0])
    assert track_rms(np.zeros(0), np.array([0])).shape == (0,)
