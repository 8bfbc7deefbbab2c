"""Coupling: nearest-surface mapping, participant protocol, schemes and transports.

Imports only NumPy/SciPy at import time (no numba, no dolfinx; mpi4py and h5py lazily).
"""
from .config import CLI_SCHEMES, CouplingConfig, load as load_config, scheme_from_cli
from .mapping import NearestSurfaceMap, WatchPoints
from .protocol import (AnalyticFluid, CouplingError, FaultySolid, Participant, PrescribedSolid,
                       SpringSolid)
from .schemes import (CouplingWarning, FluidOnly, OneWay, Scheme, SerialExplicit, SerialImplicit,
                      StepReport, make_scheme)
from .transport import (InProcessTransport, MPILink, PeerError, RemoteSolid, launch_mpi,
                        mpirun_command, serve_solid, split_world)
from .loads import LoadRecorder, LoadReplay, replay_loads
from .participants import FluidParticipant, SolidParticipant, check_interface

__all__ = [n for n in dir() if not n.startswith("_")]
