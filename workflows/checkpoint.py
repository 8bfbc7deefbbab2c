"""Checkpoints of a run, and restarts from them (``--checkpoint-every T``, ``--restart DIR``).

A checkpoint is one file in the run's output folder, ``checkpoint_<step>.pkl``: a pickled dict
of plain arrays and numbers (the fluid solver's state and counters, the structure's fields and
time-integration history, the coupling scheme's accelerator history and mapping, the loop's
output positions), written atomically (a temporary file beside it, synced, renamed); the
newest ``KEEP`` are kept. A run with two processes writes the structure's part from the Solid
process, one file per rank beside it (``checkpoint_<step>.solid<rank>.pkl``).

A restart reads the folder's ``config.toml`` and newest checkpoint, cuts every time series
(CSV rows, particle frames, structure frames, recorded loads) back to the checkpoint's time,
and continues, appending: the series have no gap and no duplicate row.
"""
from __future__ import annotations

import pickle
import re
import xml.etree.ElementTree as ET
from pathlib import Path

FORMAT = 1
KEEP = 2
PATTERN = re.compile(r"checkpoint_(\d+)\.pkl$")


def path_for(out_dir: Path, step: int) -> Path:
    return Path(out_dir) / f"checkpoint_{step:09d}.pkl"


def _atomic_pickle(path: Path, obj) -> None:
    from workflows.output import replace_atomically
    replace_atomically(path, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def write(out_dir: Path, step: int, state: dict) -> Path:
    """Write the fluid side's checkpoint for ``step`` and drop all but the newest ``KEEP``
    (with their solid files)."""
    p = path_for(out_dir, step)
    _atomic_pickle(p, dict(state, format=FORMAT))
    for old in sorted(all_checkpoints(out_dir))[:-KEEP]:
        old.unlink(missing_ok=True)
        for s in old.parent.glob(old.stem + ".solid*.pkl"):
            s.unlink(missing_ok=True)
    return p


def write_solid(prefix: Path, rank: int, state) -> None:
    """The structure's part, from its own process (``prefix``: the checkpoint's path)."""
    _atomic_pickle(Path(prefix).with_suffix(f".solid{rank}.pkl"), state)


def read_solid(prefix: Path, rank: int):
    with open(Path(prefix).with_suffix(f".solid{rank}.pkl"), "rb") as f:
        return pickle.load(f)


def all_checkpoints(out_dir: Path) -> list[Path]:
    return sorted(p for p in Path(out_dir).glob("checkpoint_*.pkl") if PATTERN.search(p.name))


def latest(out_dir: Path) -> Path | None:
    c = all_checkpoints(out_dir)
    return c[-1] if c else None


def read(path: Path) -> dict:
    from workflows.config import ConfigError
    try:
        with open(path, "rb") as f:
            d = pickle.load(f)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError) as e:
        raise ConfigError(f"--restart: {path} cannot be read as a checkpoint: {e}") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise ConfigError(f"--restart: {path} is not a checkpoint of this version "
                          f"(format {d.get('format') if isinstance(d, dict) else '?'})")
    return d


# --- cutting the series back to the checkpoint's time ------------------------------------------

def cut_csv(path: Path, t: float, eps: float = 1e-12) -> None:
    """Keep the comment lines, the header and the rows with time <= t of a series CSV."""
    if not path.is_file():
        return
    with open(path, newline="") as f:             # keep the csv module's \r\n
        lines = f.read().splitlines(keepends=True)
    keep, header = [], False
    for ln in lines:
        if ln.startswith("#") or not header:
            keep.append(ln)
            header = header or not ln.startswith("#")
            continue
        try:
            tt = float(ln.split(",", 1)[0])
        except ValueError:
            continue                      # a row cut short by a kill
        if not ln.endswith("\n"):
            continue
        if tt <= t + eps * max(1.0, abs(t)):
            keep.append(ln)
    from workflows.output import replace_atomically
    replace_atomically(path, "".join(keep))


def cut_particles(out_dir: Path, t: float) -> list[tuple[float, int]]:
    """Drop the particle frames after t from ``particles.h5``; the frames kept (t, n)."""
    import h5py
    p = Path(out_dir) / "particles.h5"
    if not p.is_file():
        return []
    kept = []
    with h5py.File(p, "a") as f:
        for name in sorted(f.keys()):
            g = f[name]
            tt = float(g.attrs["t"])
            if tt > t + 1e-12:
                del f[name]
            else:
                kept.append((tt, int(g["x"].shape[0])))
    return kept


def cut_structure_xdmf(path: Path, t: float) -> None:
    """Drop the time steps after t from a dolfinx XDMF index and their datasets from its HDF5
    file (a restart writes them again). An index cut short by a kill (dolfinx rewrites it in
    place) is read from the copy of its last whole frame (``structure.xdmf.last``); datasets
    of a frame the kill interrupted, in the HDF5 file but not in the index, are dropped too."""
    from structure.solver import last_index
    path = Path(path)
    if not path.is_file():
        return
    ET.register_namespace("xi", "http://www.w3.org/2001/XInclude")   # keep dolfinx's prefix
    tree = _read_index(path, last_index(path))
    data: list[str] = []
    for coll in tree.iter("Grid"):
        drop = []
        for g in list(coll):
            if g.tag != "Grid":
                continue
            tm = g.find("Time")
            if tm is not None and float(tm.get("Value", "0")) > t + 1e-12:
                drop.append(g)
        for g in drop:
            coll.remove(g)
            data += [d.text.strip() for d in g.iter("DataItem") if d.text and ":" in d.text]
    listed: dict[str, list[str]] = {}         # the dropped frames' datasets, by file
    for d in tree.iter("DataItem"):
        if d.text and ":" in d.text:
            listed.setdefault(d.text.strip().partition(":")[0], [])
    for item in data:
        fname, _, dset = item.partition(":")
        listed.setdefault(fname, []).append(dset)
    for fname, dsets in listed.items():
        _drop_frames_after(path.parent / fname, t, dsets)
    from workflows.output import replace_atomically
    text = '<?xml version="1.0"?>\n' + ET.tostring(tree.getroot(), encoding="unicode")
    replace_atomically(path, text)
    replace_atomically(last_index(path), text)


def _read_index(path: Path, last: Path):
    """The XDMF index at ``path``, or (cut short) the copy ``last`` of its last whole frame."""
    from workflows.config import ConfigError
    try:
        return ET.parse(path)
    except ET.ParseError:
        if last.is_file():
            return ET.parse(last)
        raise ConfigError(f"--restart: {path} is cut short (the run was killed while writing "
                          f"it) and there is no {last.name} beside it") from None


def _drop_frames_after(h5: Path, t: float, dsets: list[str]) -> None:
    """Delete from ``h5`` the datasets ``dsets`` and every ``/Function/<name>/<time>`` of a time
    after ``t`` (dolfinx names a frame's dataset by its time, '.' written '_': also those of a
    frame the index never listed)."""
    import h5py
    if not h5.is_file():
        return
    with h5py.File(h5, "a") as f:
        for dset in dsets:
            if dset in f:
                del f[dset]
        for fn in list(f.get("Function", {})):
            grp = f["Function"][fn]
            for name in list(grp):
                try:
                    tn = float(name.replace("_", "."))
                except ValueError:
                    continue
                if tn > t + 1e-12:
                    del grp[name]


def cut_loads(path: Path, n: int) -> None:
    """Keep the first ``n`` records of a ``loads.h5``."""
    import h5py
    path = Path(path)
    if not path.is_file():
        return
    with h5py.File(path, "a") as f:
        if "t" in f:
            f["t"].resize((n,))
            f["forces"].resize((n,) + f["forces"].shape[1:])

