"""HDF5 output.  The layout is an interface other tools read; extend it, never rename.

root attrs   pancoat_version, scene (resolved TOML text), dt, steps, wall_seconds, complete;
             engine_seconds, output_seconds (the wall time in the engine's steps and in
             taking and writing frames);
             drum runs add settle_time = rotation_start (s the drum stood still first),
             settle_reason, and once the settle ends fill_fraction_reached (from the
             settled bed's free surface), settled_angle_deg, settled_mean_speed;
             resumed = how many times `pancoat run --resume` continued the run (absent
             when never)
/particles   mass (N), inertia (N,3) body frame, fixed (N); attrs shape + its dimensions [m]
/frames      time (F), position (F,N,3), orientation (F,N,4) w,x,y,z body->world,
             velocity (F,N,3), angular_velocity (F,N,3) world frame, drum_angle (F);
             attr fields = the per-particle fields written.  A scene's [output].fields
             picks which of the four are written: the others are simply absent (same
             names, nothing renamed); time, drum_angle, contacts and energy always are.
/contacts    counts (F,K), attr pairs = the K column names
/energy      time, kinetic, potential
/coating     only with [[spray]] (core/spray.py): mass (F,N) kg of solids, hits (F,N) rays,
             region_mass (F,N,3) upper cap, lower cap, band (spheres: all in column 0),
             emitted, wall_loss, missed (F) kg cumulative; per gun nozzle_emitted,
             nozzle_particles, nozzle_wall_loss, nozzle_missed (F,K) kg; cast_count (F);
             map (N,B) kg and map_hits (N,B) rays per body-frame bin at the last frame,
             its attrs the bin layout (core/spray_bins.py); passes_rays and passes_zone
             (M,4) particle, t_in, t_out [s], hits of each closed spray-zone pass; attrs ray_mass,
             interval, rays, solids_rate, film_density, start_time, stop_time, nozzle_positions,
             nozzle_directions.  Every mass is a whole number of rays times ray_mass, so
             emitted = sum(mass) + wall_loss + missed holds exactly.
Datasets are chunked one frame per chunk, shuffled and gzip-compressed, and resizable
along F.  The file is flushed after every frame, so a run stopped by Ctrl-C, SIGTERM or
a numerical failure leaves a readable file with ``complete = False``.
Velocities are leapfrog half-step values v(t - dt/2).

Beside the run, ``OUT.h5`` -> ``OUT.checkpoint.h5`` holds its checkpoint: the complete
state at one step, written atomically every run.checkpoint_interval of wall time, when
the run is stopped and at its end (its layout: core/checkpoint.py).  A resumed run cuts
the frames written after the checkpoint and appends from there (RunWriter.append).
"""
from __future__ import annotations

import time as _time

import h5py
import numpy as np

from ._engine import IMPACT_EDGES

SCHEMA_VERSION = 1
#: per-particle frame fields and their widths (scene [output].fields picks among them)
FIELD_WIDTH = {"position": 3, "orientation": 4, "velocity": 3, "angular_velocity": 3}


def _framed(group, name, n, width, dtype="f8"):
    shape = (0, n, width) if width else (0, n)
    chunks = (1, max(n, 1), width) if width else (1, max(n, 1))
    # a chunk may not exceed a fixed dimension: with no particles the N axis is left open
    maxshape = (None, n if n else None) + shape[2:]
    return group.create_dataset(name, shape=shape, maxshape=maxshape, dtype=dtype,
                                chunks=chunks, compression="gzip", compression_opts=4, shuffle=True)


def _series(group, name, dtype="f8"):
    return group.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(256,))


class RunWriter:
    """Writes one run.  Use as a context manager; ``close(complete=True)`` at the end."""

    def __init__(self, path, sim, version: str):
        self.path = str(path)
        self.sim = sim
        self.f = f = h5py.File(self.path, "w")
        self.t0 = _time.perf_counter()
        scene = sim.scene
        f.attrs["pancoat_version"] = version
        f.attrs["schema_version"] = SCHEMA_VERSION
        f.attrs["scene"] = scene.to_toml()
        f.attrs["dt"] = sim.dt
        f.attrs["dt_reason"] = sim.timestep.reason
        f.attrs["steps"] = 0
        f.attrs["wall_seconds"] = 0.0
        # where the wall time went (extends the root attrs): engine steps, frames
        self.engine_seconds = self.output_seconds = self.wall_seconds = 0.0
        f.attrs["engine_seconds"] = f.attrs["output_seconds"] = 0.0
        f.attrs["complete"] = False
        if scene.drum is not None:
            f.attrs["settle_time"] = f.attrs["rotation_start"] = sim.rotation_start
            f.attrs["settle_reason"] = sim.settle_reason
        self._settled_written = False
        n = sim.n
        p = f.create_group("particles")
        p.create_dataset("mass", data=sim.state["mass"])
        p.create_dataset("inertia", data=sim.state["inertia"])
        p.create_dataset("fixed", data=sim.state["fixed"].astype(bool))
        p.attrs["shape"] = scene.particles.shape
        for key, value in scene.particles.body_shape.attrs().items():   # the shape's scene keys
            p.attrs[key] = value
        fr = f.create_group("frames")
        self.time = _series(fr, "time")
        self.fields = tuple(scene.output.fields)
        fr.attrs["fields"] = np.array(self.fields, dtype=h5py.string_dtype())
        self.framed = {name: _framed(fr, name, n, FIELD_WIDTH[name]) for name in self.fields}
        self.drum_angle = _series(fr, "drum_angle")
        c = f.create_group("contacts")
        k = len(sim.count_columns)
        self.counts = c.create_dataset("counts", shape=(0, k), maxshape=(None, k), dtype="i8",
                                       chunks=(256, max(k, 1)))
        c.attrs["pairs"] = np.array(sim.count_columns, dtype=h5py.string_dtype())
        # contact starts so far by kind and impact energy (Engine.impacts), cumulative
        kinds = sim.impact_kinds
        self.impacts = c.create_dataset("impacts", shape=(0, len(kinds), len(IMPACT_EDGES) - 1),
                                        maxshape=(None, len(kinds), len(IMPACT_EDGES) - 1), dtype="i8",
                                        chunks=(16, len(kinds), len(IMPACT_EDGES) - 1),
                                        compression="gzip", compression_opts=4)
        self.impacts.attrs["kinds"] = np.array(kinds, dtype=h5py.string_dtype())
        self.impacts.attrs["edges"] = np.asarray(IMPACT_EDGES)
        self.impacts.attrs["energy"] = "m* v_n^2 / 2 at a contact's first touch [J]; cumulative counts"
        e = f.create_group("energy")
        self.e_time = _series(e, "time")
        self.kinetic = _series(e, "kinetic")
        self.potential = _series(e, "potential")
        self.coating = _CoatingOut(f, sim) if getattr(sim, "coater", None) is not None else None
        self.frames = 0
        self.last_time = None        # the time of the last frame written [s]
        self._base = (0.0, 0.0)      # engine and frame seconds of earlier sessions

    @classmethod
    def append(cls, path, sim, frames: int) -> "RunWriter":
        """Reopen the run file ``path`` of ``sim``'s scene to continue it (a resume from
        its checkpoint): the frames from index ``frames`` on (written after the
        checkpoint) are cut, the next write appends, the wall-time attrs go on adding up,
        and the root attr ``resumed`` counts the resumes."""
        self = cls.__new__(cls)
        self.path = str(path)
        self.sim = sim
        self.f = f = h5py.File(self.path, "r+")
        fr, c, e = f["frames"], f["contacts"], f["energy"]
        self.fields = tuple(str(x.decode() if isinstance(x, bytes) else x) for x in fr.attrs["fields"])
        self.time, self.drum_angle = fr["time"], fr["drum_angle"]
        self.framed = {name: fr[name] for name in self.fields}
        self.counts = c["counts"]
        self.impacts = c["impacts"] if "impacts" in c else None
        self.e_time, self.kinetic, self.potential = e["time"], e["kinetic"], e["potential"]
        for ds in (self.time, self.drum_angle, self.e_time, self.kinetic, self.potential, self.counts,
                   *([self.impacts] if self.impacts is not None else []), *self.framed.values()):
            if ds.shape[0] < frames:
                f.close()
                raise ValueError(f"{path}: {ds.name} holds {ds.shape[0]} frames, fewer than {frames}")
            ds.resize((frames,) + ds.shape[1:])
        self.coating = None
        if getattr(sim, "coater", None) is not None:
            if "coating" not in f:
                f.close()
                raise ValueError(f"{path}: has no /coating group, but the scene has [[spray]]")
            self.coating = _CoatingOut(f, sim, create=False)
            self.coating.cut(frames)
        self.frames = frames
        self.last_time = float(self.time[frames - 1]) if frames else None
        a = f.attrs
        self.wall_seconds = float(a.get("wall_seconds", 0.0))
        self.t0 = _time.perf_counter() - self.wall_seconds
        self._base = (float(a.get("engine_seconds", 0.0)), float(a.get("output_seconds", 0.0)))
        self.engine_seconds, self.output_seconds = self._base
        a["resumed"] = int(a.get("resumed", 0)) + 1
        a["complete"] = False
        # the settle report comes with the frame that ends the settle: gone with it if cut
        self._settled_written = bool(getattr(sim, "settled", None))
        if not self._settled_written:
            for k in ("fill_fraction_reached", "settled_angle_deg", "settled_mean_speed", "settled_surface",
                      "settled_time"):
                if k in a:
                    del a[k]
        f.flush()
        return self

    def write(self, frame: dict) -> None:
        i = self.frames
        for ds in (self.time, self.drum_angle, self.e_time, self.kinetic, self.potential):
            ds.resize((i + 1,))
        for ds in self.framed.values():
            ds.resize((i + 1,) + ds.shape[1:])
        self.counts.resize((i + 1, self.counts.shape[1]))
        if self.impacts is not None:
            self.impacts.resize((i + 1,) + self.impacts.shape[1:])
            self.impacts[i] = frame["impacts"]
        self.time[i] = frame["time"]
        for name, ds in self.framed.items():
            ds[i] = frame[name]
        self.drum_angle[i] = frame["drum_angle"]
        self.counts[i] = frame["counts"]
        self.e_time[i] = frame["time"]
        self.kinetic[i] = frame["kinetic"]
        self.potential[i] = frame["potential"]
        if self.coating is not None:
            self.coating.write(i, frame)
        self.frames = i + 1
        self.last_time = frame["time"]
        settled = getattr(self.sim, "settled", None)
        if settled and not self._settled_written:
            for k, v in settled.items():
                self.f.attrs[k] = v
            self._settled_written = True
        self._stamp()
        self.f.flush()

    def note_timing(self, engine_seconds: float, output_seconds: float) -> None:
        """The runner's split of the wall time so far (stamped with the next frame)."""
        self.engine_seconds = self._base[0] + engine_seconds
        self.output_seconds = self._base[1] + output_seconds

    def _stamp(self) -> None:
        self.f.attrs["steps"] = self.sim.step
        self.wall_seconds = _time.perf_counter() - self.t0
        self.f.attrs["wall_seconds"] = self.wall_seconds
        self.f.attrs["engine_seconds"] = self.engine_seconds
        self.f.attrs["output_seconds"] = self.output_seconds

    def close(self, complete: bool, failure: str | None = None) -> None:
        if self.f is None:
            return
        self._stamp()
        if self.coating is not None:
            self.coating.finish()
        self.f.attrs["complete"] = bool(complete)
        if failure:
            self.f.attrs["failure"] = failure
        self.f.close()
        self.f = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close(complete=False)
        return False


class _CoatingOut:
    """The /coating group of a run with [[spray]] (see the module docstring)."""

    PER_GUN = ("nozzle_emitted", "nozzle_particles", "nozzle_wall_loss", "nozzle_missed")

    def __init__(self, f, sim, create: bool = True):
        self.sim, c = sim, sim.coater
        n, k = sim.n, len(c.nozzles)
        if create:
            g = f.create_group("coating")
            _framed(g, "mass", n, 0)
            _framed(g, "hits", n, 0, dtype="i8")
            _framed(g, "region_mass", n, 3)
            for name in ("emitted", "wall_loss", "missed"):
                _series(g, name)
            _series(g, "cast_count", dtype="i8")
            for name in self.PER_GUN:
                g.create_dataset(name, shape=(0, k), maxshape=(None, k), dtype="f8", chunks=(256, k))
            for name, dtype in (("map", "f8"), ("map_hits", "i8")):
                g.create_dataset(name, data=np.zeros((n, c.layout.n_bins), dtype))
            for key, value in c.layout.attrs().items():
                g["map"].attrs[key] = value
            for name in ("passes_rays", "passes_zone"):
                g.create_dataset(name, shape=(0, 4), maxshape=(None, 4), dtype="f8", chunks=(1024, 4))
            g.attrs["pass_columns"] = np.array(["particle", "t_in", "t_out", "hits"], dtype=h5py.string_dtype())
            g.attrs["ray_mass"] = c.ray_mass
            g.attrs["interval"] = c.interval
            g.attrs["rays"] = np.array(c.rays, np.int64)
            g.attrs["solids_rate"] = np.array([nz.solids_rate for nz in c.nozzles])
            g.attrs["film_density"] = c.film_density
            g.attrs["start_time"] = np.array([nz.start for nz in c.nozzles])
            g.attrs["stop_time"] = np.array([min(nz.stop, c.total) for nz in c.nozzles])
            g.attrs["interval_reason"] = c.interval_reason
            g.attrs["rays_reason"] = c.rays_reason
        self.g = f["coating"]
        self._stamp_nozzles()

    def _stamp_nozzles(self):
        c = self.sim.coater
        self.g.attrs["nozzle_positions"] = np.array([nz.position for nz in c.nozzles])
        self.g.attrs["nozzle_directions"] = np.array([nz.direction for nz in c.nozzles])

    def cut(self, frames: int) -> None:
        g = self.g
        for name in ("mass", "hits", "region_mass", "emitted", "wall_loss", "missed", "cast_count", *self.PER_GUN):
            ds = g[name]
            ds.resize((frames,) + ds.shape[1:])
        self._passes()

    def write(self, i: int, frame: dict) -> None:
        g, c = self.g, self.sim.coater
        co = frame["coating"]
        m = c.ray_mass
        for name in ("mass", "hits", "region_mass", "emitted", "wall_loss", "missed", "cast_count", *self.PER_GUN):
            ds = g[name]
            ds.resize((i + 1,) + ds.shape[1:])
        g["hits"][i] = co["hits"]
        g["mass"][i] = co["hits"] * m
        g["region_mass"][i] = co["region_hits"] * m
        nc = co["nozzle_counts"]
        g["emitted"][i] = nc[:, 0].sum() * m
        g["wall_loss"][i] = nc[:, 2:5].sum() * m
        g["missed"][i] = nc[:, 5].sum() * m
        g["cast_count"][i] = co["casts"]
        g["nozzle_emitted"][i] = nc[:, 0] * m
        g["nozzle_particles"][i] = nc[:, 1] * m
        g["nozzle_wall_loss"][i] = nc[:, 2:5].sum(axis=1) * m
        g["nozzle_missed"][i] = nc[:, 5] * m
        self.finish()

    def finish(self) -> None:
        """The map, the closed passes and the placed nozzles as they are now."""
        c = self.sim.coater
        self.g["map_hits"][...] = c.map_hits
        self.g["map"][...] = c.map_hits * c.ray_mass
        self._passes()
        self._stamp_nozzles()

    def _passes(self) -> None:
        c = self.sim.coater
        for name, p in (("passes_rays", c.rays_passes), ("passes_zone", c.zone_passes)):
            tab = p.table()
            ds = self.g[name]
            ds.resize((len(tab), tab.shape[1]))
            if len(tab):
                ds[...] = tab


def read_run(path) -> dict:
    """The whole file as numpy arrays and attrs (small runs, tests, analysis)."""
    out = {}
    with h5py.File(path, "r") as f:
        out["attrs"] = dict(f.attrs)
        for g in ("particles", "frames", "contacts", "energy") + (("coating",) if "coating" in f else ()):
            out[g] = {k: f[g][k][()] for k in f[g]}
            out[g + "_attrs"] = dict(f[g].attrs)
    return out
