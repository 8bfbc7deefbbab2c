"""What a fluid run writes: gauges, force meters, fronts, particle snapshots, pictures.

``FluidOutputs`` samples a solver into the run's output folder (``workflows.output.RunOutput``):

- ``probes.csv``: ``t`` then one column per pressure gauge (Pa, Shepard-interpolated, empty
  when dry) and per water-level gauge (m);
- ``force.csv``: ``t`` then ``<meter>_Fx``, ``<meter>_Fy`` (N/m) per force meter;
- ``front.csv``: ``t, x_front`` (m, from ``front_origin``) where a surge front is tracked;
- ``particles.h5`` + ``particles.xdmf``: snapshots (position, velocity, pressure, kind) that
  ParaView opens (File > Open > particles.xdmf, Xdmf3 reader, then "Point Gaussian");
- ``snap_NNNN.png``: particles coloured by pressure; ``*.png`` plots of the time series.

Every time series is flushed as it grows, so a run that stops keeps what it computed.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from fluid.geometry import FLUID


class ParticleWriter:
    """HDF5 snapshots with an XDMF index. The HDF5 file is open only while a frame is written
    (so it is whole on disk between frames, also after a kill -9) and the index is replaced
    atomically after every frame, so both are always valid."""

    def __init__(self, directory: Path, dim: int, frames: list | None = None):
        """``frames``: (t, n) of the frames already in ``particles.h5`` (a restart appends)."""
        import h5py
        self.dir = Path(directory)
        self.h5path = self.dir / "particles.h5"
        self.xdmf = self.dir / "particles.xdmf"
        if frames is None:
            h5py.File(self.h5path, "w").close()
        self.f = None
        self.dim = dim
        self.frames: list[tuple[float, int]] = list(frames or [])

    def write(self, t, x, v, p, kind):
        import h5py
        k = len(self.frames)             # (a restart cut the later frames: their names are free)
        n = x.shape[0]
        X = np.zeros((n, 3))
        X[:, : self.dim] = x
        U = np.zeros((n, 3))
        U[:, : self.dim] = v
        with h5py.File(self.h5path, "a") as f:
            if f"frame{k:05d}" in f:     # a write cut short (Ctrl-C, SIGTERM): written anew
                del f[f"frame{k:05d}"]
            g = f.create_group(f"frame{k:05d}")
            g["x"] = X
            g["v"] = U
            g["p"] = p
            g["kind"] = kind.astype(np.int32)
            g.attrs["t"] = t
        self.frames.append((t, n))
        self._write_xdmf()

    def _write_xdmf(self):
        name = self.h5path.name
        grids = []
        for k, (t, n) in enumerate(self.frames):
            fr = f"frame{k:05d}"
            grids.append(f"""      <Grid Name="{fr}" GridType="Uniform">
        <Time Value="{t:.9g}"/>
        <Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>
        <Geometry GeometryType="XYZ">
          <DataItem Dimensions="{n} 3" NumberType="Float" Precision="8" Format="HDF">{name}:/{fr}/x</DataItem>
        </Geometry>
        <Attribute Name="pressure" AttributeType="Scalar" Center="Node">
          <DataItem Dimensions="{n}" NumberType="Float" Precision="8" Format="HDF">{name}:/{fr}/p</DataItem>
        </Attribute>
        <Attribute Name="velocity" AttributeType="Vector" Center="Node">
          <DataItem Dimensions="{n} 3" NumberType="Float" Precision="8" Format="HDF">{name}:/{fr}/v</DataItem>
        </Attribute>
        <Attribute Name="kind" AttributeType="Scalar" Center="Node">
          <DataItem Dimensions="{n}" NumberType="Int" Precision="4" Format="HDF">{name}:/{fr}/kind</DataItem>
        </Attribute>
      </Grid>""")
        text = ('<?xml version="1.0"?>\n<Xdmf Version="3.0">\n  <Domain>\n'
                '    <Grid Name="particles" GridType="Collection" CollectionType="Temporal">\n'
                + "\n".join(grids) + "\n    </Grid>\n  </Domain>\n</Xdmf>\n")
        tmp = self.xdmf.with_suffix(".xdmf.tmp")
        try:
            tmp.write_text(text)
            tmp.replace(self.xdmf)
        finally:
            tmp.unlink(missing_ok=True)

    def close(self):
        if self.f:
            self.f.close()
            self.f = None


def snapshot_png(path, solver, title="", vmax=None, extra=None):
    """Particles coloured by pressure, each drawn one spacing wide; fixed walls dark grey,
    moving boundaries (a structure's wetted body) brick red, so the scene reads at a glance."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from fluid.geometry import MOVING, WALL
    x, p, kind = solver.x, solver.p, solver.kind
    fl = kind == FLUID
    lo, hi = x.min(axis=0) - solver.dx, x.max(axis=0) + solver.dx
    w = 9.0
    hgt = max(2.5, min(7.0, w * (hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-9) + 1.0))
    fig, ax = plt.subplots(figsize=(w, hgt))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    fig.tight_layout()
    # a marker one spacing wide: points per data unit of the (equal-aspect) axes
    bb = ax.get_window_extent()
    ppu = min(bb.width / (hi[0] - lo[0]), bb.height / (hi[1] - lo[1])) * 72.0 / fig.dpi
    s = max(0.3, (0.95 * solver.dx * ppu) ** 2)
    for k, colour in ((WALL, "0.35"), (MOVING, "#b03a2e")):
        sel = kind == k
        ax.scatter(x[sel, 0], x[sel, 1], s=s, c=colour, marker="s", linewidths=0)
    sc = ax.scatter(x[fl, 0], x[fl, 1], s=s, c=p[fl], cmap="viridis", vmin=0.0,
                    vmax=vmax if vmax else max(float(np.nanmax(p[fl])) if fl.any() else 1.0, 1.0),
                    linewidths=0)
    if extra is not None:
        extra(ax)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"t = {solver.t:.3f} s")
    fig.colorbar(sc, ax=ax, label="pressure [Pa]", shrink=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


PLOT_BINS = 2000   # the most min/max pairs a plotted line keeps (the picture is ~700 px wide)


def envelope(t, y, bins: int = PLOT_BINS):
    """A long series thinned for drawing: in each of ``bins`` runs of consecutive samples its
    smallest and largest finite value, in time order, so that every peak and trough is drawn;
    a run with no finite value gives one NaN (the line breaks there, as on the dry stretches
    of a gauge). A series of at most 2 ``bins`` samples is returned as it is. matplotlib's
    renderer holds memory in proportion to the samples drawn, so a long run's pictures would
    cost memory in proportion to its length (docs/decisions/0040-long-run-memory.md); the
    thinned line looks the same at the picture's width."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    n = t.shape[0]
    if n <= 2 * bins:
        return t, y
    edges = np.linspace(0, n, bins + 1).astype(np.int64)
    keep = []
    for a, b in zip(edges[:-1], edges[1:]):
        seg = y[a:b]
        ok = np.isfinite(seg)
        if not ok.any():
            keep.append(-(a + 1))           # a NaN at this run's first sample
            continue
        i = a + int(np.argmin(np.where(ok, seg, np.inf)))
        j = a + int(np.argmax(np.where(ok, seg, -np.inf)))
        keep.extend((i, j) if i <= j else (j, i))
    idx = np.array(keep, np.int64)
    nan = idx < 0
    idx = np.where(nan, -idx - 1, idx)
    yo = y[idx].copy()
    yo[nan] = np.nan
    return t[idx], yo


def plot_series(path, ts, columns, ylabel, title="", mean_window=None):
    """The columns of a time series against t; with ``mean_window`` (s) each is drawn light,
    with its centred running mean over that window on top (what a gauge or meter with a
    finite response reads; ``fluid.signals.running_mean``). Long series are drawn thinned
    (:func:`envelope`); the mean is taken over every sample first."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from fluid.signals import running_mean
    a = ts.array()
    if a.size == 0:
        return
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, c in enumerate(columns):
        k = ts.columns.index(c)
        if mean_window:
            ax.plot(*envelope(a[:, 0], a[:, k]), color=f"C{i}", lw=0.6, alpha=0.35)
            m = running_mean(a[:, 0], a[:, k], mean_window, centred=True)
            ax.plot(*envelope(a[:, 0], m), color=f"C{i}", lw=1.4,
                    label=f"{c} ({1e3 * mean_window:g} ms mean)")
        else:
            ax.plot(*envelope(a[:, 0], a[:, k]), label=c, lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


class FluidOutputs:
    """Samples gauges and meters every call, snapshots on request (see module docstring)."""

    def __init__(self, out, solver, gauges=None, levels=None, meters=None, front=None,
                 snapshots=True, png=True, png_vmax=None, extra_png=None, resume=None):
        """``resume``: a restart's {"frames": [(t, n), ...] kept in particles.h5, "n_png": the
        next picture's number}: the series are appended to."""
        self.out = out
        self.solver = solver
        self.gauges = dict(gauges or {})
        self.levels = dict(levels or {})        # name -> x of a water-level gauge
        self.meters = list(meters or [])
        self.front = front                      # dict(origin=x0, direction=+1/-1) or None
        g_cols = ["t"] + list(self.gauges) + list(self.levels)
        again = resume is not None
        self.probes = out.timeseries("probes.csv", g_cols,
                                     "pressure gauges [Pa] (empty: dry), water levels [m]", resume=again)
        self.force = out.timeseries("force.csv", ["t"] + [f"{m}_{c}" for m in self.meters
                                                         for c in ("Fx", "Fy", "Fz")[: solver.dim]],
                                    "pressure force of the fluid on each named boundary [N/m in 2-D]",
                                    resume=again)
        self.front_ts = out.timeseries("front.csv", ["t", "x_front"],
                                       "surge-front position from the origin [m]",
                                       resume=again) if front else None
        self.writer = ParticleWriter(out.dir, solver.dim, resume["frames"] if again else None) \
            if snapshots else None
        self.png = png
        self.png_vmax = png_vmax
        self.extra_png = extra_png
        self.n_png = resume["n_png"] if again else 0
        self._gpts = np.array(list(self.gauges.values()), float).reshape(-1, solver.dim)

    def water_level(self, xg):
        s = self.solver
        fl = s.kind == FLUID
        near = fl & (np.abs(s.x[:, 0] - xg) < s.h)
        return float(s.x[near, 1].max() + 0.5 * s.dx) if near.any() else 0.0

    def front_position(self):
        s = self.solver
        fl = s.kind == FLUID
        d = self.front.get("direction", 1.0)
        xs = s.x[fl, 0] * d
        # the front: the farthest fluid particle that still has a fluid neighbour (no spray)
        order = np.sort(xs)[::-1]
        gap = 2.0 * s.dx
        for k in range(min(len(order) - 1, 200)):
            if order[k] - order[k + 1] < gap:
                return float(order[k] * d + 0.5 * s.dx * d - self.front["origin"]) * d
        return float(order[0] * d - self.front["origin"]) * d

    def sample(self):
        s = self.solver
        row = [s.t]
        if len(self._gpts):
            row += list(s.pressure_at(self._gpts))
        row += [self.water_level(x) for x in self.levels.values()]
        self.probes.append(row)
        if self.meters:
            self.force.append([s.t] + [v for m in self.meters for v in s.boundary_force(m)])
        if self.front_ts is not None:
            self.front_ts.append([s.t, self.front_position()])

    def snapshot(self, tag=""):
        s = self.solver
        if self.writer is not None:
            self.writer.write(s.t, s.x, s.v, s.p, s.kind)
        if self.png:
            snapshot_png(self.out.path(f"snap_{self.n_png:04d}.png"), s,
                         title=f"{tag} t = {s.t:.3f} s".strip(), vmax=self.png_vmax,
                         extra=self.extra_png)
            self.n_png += 1

    def plots(self):
        """The series' pictures at the end of a run (none with ``png`` off)."""
        from fluid.signals import AVG_WINDOW_S
        if not self.png:
            return
        if len(self.gauges):
            plot_series(self.out.path("probes.png"), self.probes, list(self.gauges),
                        "pressure [Pa]", "pressure gauges (light: every step)", AVG_WINDOW_S)
        if len(self.levels):
            plot_series(self.out.path("levels.png"), self.probes, list(self.levels),
                        "water level [m]", "water-level gauges")
        if self.meters:
            plot_series(self.out.path("force.png"), self.force, self.force.columns[1:],
                        "force [N/m]", "force meters (light: every step)", AVG_WINDOW_S)
        if self.front_ts is not None:
            plot_series(self.out.path("front.png"), self.front_ts, ["x_front"], "front [m]",
                        "surge front")

    def close(self):
        self.out.flush()
        if self.writer is not None:
            self.writer.close()
