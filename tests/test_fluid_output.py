"""fluid.output: the thinning of long series for the pictures."""
import numpy as np

from fluid.output import envelope


def test_short_series_drawn_as_they_are():
    t = np.linspace(0.0, 1.0, 50)
    y = np.sin(t)
    tt, yy = envelope(t, y, bins=25)
    assert tt is t or np.array_equal(tt, t)
    assert np.array_equal(yy, y)


def test_every_bins_extremes_kept_in_time_order():
    rng = np.random.default_rng(3)
    n, bins = 10_000, 100
    t = np.cumsum(rng.uniform(1e-4, 3e-4, n))
    y = rng.normal(size=n)
    y[1234] = 50.0                                  # a one-sample spike
    y[8765] = -40.0
    tt, yy = envelope(t, y, bins=bins)
    assert tt.size == 2 * bins
    assert np.all(np.diff(tt) >= 0.0)
    assert yy.max() == 50.0 and yy.min() == -40.0
    edges = np.linspace(0, n, bins + 1).astype(int)
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (tt >= t[a]) & (tt <= t[b - 1])
        assert np.isclose(yy[sel].max(), y[a:b].max())
        assert np.isclose(yy[sel].min(), y[a:b].min())


def test_dry_stretches_stay_breaks():
    n = 8_000
    t = np.arange(n) * 1e-3
    y = np.where((t > 2.0) & (t < 4.0), np.nan, np.cos(t))
    tt, yy = envelope(t, y, bins=200)
    dry = (tt > 2.05) & (tt < 3.95)
    assert dry.any() and np.all(np.isnan(yy[dry]))
    assert np.all(np.isfinite(yy[tt < 1.95]))


def test_a_frame_cut_short_is_written_anew(tmp_path):
    """A snapshot interrupted after its group was made (Ctrl-C, SIGTERM mid-write): the next
    write of that frame (the last good state, as the time loop writes it) replaces it."""
    import h5py
    from fluid.output import ParticleWriter
    w = ParticleWriter(tmp_path, 2)
    with h5py.File(w.h5path, "a") as f:
        f.create_group("frame00000")["x"] = np.zeros((1, 3))        # the write cut short
    x = np.ones((4, 2))
    w.write(0.5, x, x, np.ones(4), np.zeros(4, np.int8))
    with h5py.File(w.h5path, "r") as f:
        assert list(f) == ["frame00000"] and f["frame00000"]["x"].shape == (4, 3)
        assert f["frame00000"].attrs["t"] == 0.5
