# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""The hot loop: broad phase, narrow phase, force laws and the integrator, GIL-free.

A step runs the scene's stage list (core/stages.py builds it once, from the scene; the
engine checks it fits and `Engine.stages` reads it back for `pancoat run --explain`).
The stages, in the order they can run:
  place_members    clumps: members follow their bodies' poses;
  neighbours       the Verlet list, rebuilt from a cell list when a particle has moved
                   more than half the skin since the last build (pair history carried);
  contacts_*       particle-particle contacts over the list and particle-wall contacts,
                   each through the kernel the contact table (core/contact/table.py)
                   gave its shape pair: dry; wet (with the liquid bridges' capillary
                   forces, core/_liquid.pxd); or on clump members;
  overlap_guard    the deepest overlap of the step against the limit;
  liquid_dashpots  [liquid] only: the bridges' viscous dashpots, each integrated exactly
                   against the forces above, then added to them;
  integrate        leapfrog translation (Eq. 2.3-2.4); body-frame Euler equations with
                   the predictor-corrector of Eq. 2.8-2.16 and the quaternion turned by
                   the body-frame increment (Eq. 2.50-2.52), or for isotropic inertia the
                   spin in the world frame; the speed bound is folded in;
  end_of_step      the motion budget, the drum's turn, the guard's verdict (non-finite
                   state, runaway speed) and the list's displacement check.
State is structure-of-arrays numpy memory owned by the Python `Simulation`.
"""
cimport cython
from libc.math cimport sqrt, fabs, cos, sin, floor
from libc.stdlib cimport malloc, free, calloc
from libc.string cimport memset
from cython.parallel cimport prange, threadid, parallel

cdef extern from *:
    """
    #ifdef _OPENMP
    #include <omp.h>
    static int pancoat_team_size(void) { return omp_get_num_threads(); }
    #else
    static int pancoat_team_size(void) { return 1; }
    #endif
    #if defined(__AVX2__) && defined(__FMA__)
    #define PANCOAT_INSTRUCTION_SET "x86-64-v3 (AVX2, FMA)"
    #elif defined(__AVX2__)
    #define PANCOAT_INSTRUCTION_SET "x86-64-v3 without FMA (AVX2)"
    #else
    #define PANCOAT_INSTRUCTION_SET "baseline"
    #endif
    #ifndef PANCOAT_ARCH_FLAGS
    #define PANCOAT_ARCH_FLAGS ""
    #endif
    #ifndef PANCOAT_PGO
    #define PANCOAT_PGO ""
    #endif
    /* Compile-time options: setup.py's PANCOAT_VARIANT sets them to 0 for the builds
       that measure what a part of the step costs; the product keeps all at 1.  Each
       guards a branch by a constant, so with 0 the C compiler drops the branch and with
       1 it drops the test: the product's step is the one written out below. */
    #ifndef PANCOAT_GUARD_OVERLAP
    #define PANCOAT_GUARD_OVERLAP 1
    #endif
    #ifndef PANCOAT_GUARD_SPEED
    #define PANCOAT_GUARD_SPEED 1
    #endif
    #ifndef PANCOAT_LIQUID
    #define PANCOAT_LIQUID 1
    #endif
    """
    int pancoat_team_size() noexcept nogil
    const char* PANCOAT_INSTRUCTION_SET
    const char* PANCOAT_ARCH_FLAGS
    const char* PANCOAT_PGO
    enum:
        PANCOAT_GUARD_OVERLAP    # the run-time guard's deepest-overlap tracking and check
        PANCOAT_GUARD_SPEED      # the run-time guard's speed bound (and non-finite check)
        PANCOAT_LIQUID           # the liquid-bridge branches of the step

import numpy as np

#: what setup.py compiled the core for (PANCOAT_ARCH): figures quote it
INSTRUCTION_SET = PANCOAT_INSTRUCTION_SET.decode()
#: and with which instruction-set flags (a variant build for comparison uses the same)
ARCH_FLAGS = PANCOAT_ARCH_FLAGS.decode()
#: setup.py's PANCOAT_PGO: "use" for make's profile-guided build, "generate" for the
#: counting build that trains it, "" for a plain build (pip, the wheel, variant builds)
PGO = PANCOAT_PGO.decode()
#: the compile-time options left out of this build: "" for the product, else the names
#: of setup.py's PANCOAT_VARIANT (nooverlapguard, nospeedguard, noliquid), comma-separated
VARIANT = ",".join(name for name, on in (("nooverlapguard", PANCOAT_GUARD_OVERLAP),
                                          ("nospeedguard", PANCOAT_GUARD_SPEED),
                                          ("noliquid", PANCOAT_LIQUID)) if not on)

from pancoat.core.contact._types cimport *
from pancoat.core.contact._tablet cimport tablet_tablet_cached, tablet_plane, tablet_drum, TT_CACHE, TT_PIECE_ROW, tablet_shape_finish
from pancoat.core.contact._sphere cimport sphere_sphere, sphere_plane, sphere_drum
from pancoat.core._laws cimport *
from pancoat.core._liquid cimport *
from pancoat.core.contact._tablet cimport tablet_tablet_ex, tablet_drum_ex, _tb_dot, _tb_h, _tb_feat, _tb_offset, _tb_feat_radius, _tb_pair_class

# The narrow-phase kernels, by the names core/contact/table.py resolves a scene's shape
# pairs to.  The engine holds one particle-particle kernel and one per wall, fixed at
# construction; the step switches on them once per contact, nowhere else.
cpdef enum:
    KERNEL_SPHERE_SPHERE = 0
    KERNEL_TABLET_TABLET = 1
    KERNEL_SPHERE_PLANE = 2
    KERNEL_SPHERE_DRUM = 3
    KERNEL_TABLET_PLANE = 4
    KERNEL_TABLET_DRUM = 5

KERNELS = {"sphere_sphere": KERNEL_SPHERE_SPHERE, "tablet_tablet": KERNEL_TABLET_TABLET,
           "sphere_plane": KERNEL_SPHERE_PLANE, "sphere_drum": KERNEL_SPHERE_DRUM,
           "tablet_plane": KERNEL_TABLET_PLANE, "tablet_drum": KERNEL_TABLET_DRUM}
PAIR_KERNELS = (KERNEL_SPHERE_SPHERE, KERNEL_TABLET_TABLET)

# The stages of a step, by the names core/stages.py builds the scene's list from.  The
# engine runs that list, in its order, every step (Engine.stages reads it back).
cpdef enum:
    STAGE_PLACE_MEMBERS = 0      # clumps: members follow their bodies' poses
    STAGE_NEIGHBOURS = 1         # rebuild the Verlet list when a body moved half the skin
    STAGE_CONTACTS_DRY = 2       # particle-particle and particle-wall forces
    STAGE_CONTACTS_WET = 3       # the same with the liquid bridges' capillary forces
    STAGE_CONTACTS_MEMBERS = 4   # clumps: member-member and member-wall forces
    STAGE_OVERLAP_GUARD = 5      # the deepest overlap against the limit
    STAGE_LIQUID_DASHPOTS = 6    # the bridges' viscous dashpots, exact per bridge
    STAGE_INTEGRATE = 7          # leapfrog and the rotation; the speed bound folded in
    STAGE_END_OF_STEP = 8        # motion budget, drum turn, guard verdict, list check

STAGES = {"place_members": STAGE_PLACE_MEMBERS, "neighbours": STAGE_NEIGHBOURS,
          "contacts_dry": STAGE_CONTACTS_DRY, "contacts_wet": STAGE_CONTACTS_WET,
          "contacts_members": STAGE_CONTACTS_MEMBERS, "overlap_guard": STAGE_OVERLAP_GUARD,
          "liquid_dashpots": STAGE_LIQUID_DASHPOTS, "integrate": STAGE_INTEGRATE,
          "end_of_step": STAGE_END_OF_STEP}

cdef enum:
    WALL_PLANE = 0
    WALL_DRUM = 1
    MAXSTAGES = 12

cdef enum:
    RENORM_EVERY = 64    # steps between quaternion renormalisations (a power of two)

# Status codes of advance() (Python ints too: the Python layer turns them into messages).
cpdef enum:
    STATUS_OK = 0
    STATUS_NONFINITE = 1
    STATUS_OVERLAP = 2
    STATUS_SPEED = 3
    STATUS_GROW = 4    # neighbour list full: advance() grows it and goes on (never returned)

# /contacts/counts columns, in this order.
COUNT_COLUMNS = ("particle-particle patch-patch", "particle-particle rim-patch",
                 "particle-particle rim-rim", "particle-wall patch", "particle-wall rim")
cdef enum:
    NCOUNT = 5
    MAXWALLS = 4
    THREAD_PAD = 16    # 128 bytes of doubles: a cache line and its prefetched neighbour


cdef inline void quat_to_rot(const double* q, double* R) noexcept nogil:
    cdef double w = q[0], x = q[1], y = q[2], z = q[3]
    R[0] = 1.0 - 2.0 * (y * y + z * z); R[1] = 2.0 * (x * y - w * z); R[2] = 2.0 * (x * z + w * y)
    R[3] = 2.0 * (x * y + w * z); R[4] = 1.0 - 2.0 * (x * x + z * z); R[5] = 2.0 * (y * z - w * x)
    R[6] = 2.0 * (x * z - w * y); R[7] = 2.0 * (y * z + w * x); R[8] = 1.0 - 2.0 * (x * x + y * y)


cdef inline void turn_quaternion(double* q, double wx, double wy, double wz, double dt,
                                 bint body_frame, bint renormalise) noexcept nogil:
    """Turn unit quaternion q by the rotation of angle |w| dt about w (Eq. 2.50-2.52).  A
    body-frame w multiplies on the right (q <- q dq), a world-frame w on the left
    (q <- dq q).  dq is a unit quaternion to round-off, so |q| only drifts by rounding
    (~1e-16 a step): the caller renormalises every RENORM_EVERY steps, not every step."""
    cdef double th2 = (wx * wx + wy * wy + wz * wz) * (dt * dt), th, s, cw, ex, ey, ez
    cdef double qw = q[0], qx = q[1], qy = q[2], qz = q[3], nq
    if th2 == 0.0:
        return
    if th2 < 1e-4:
        # series of cos(th/2) and sin(th/2)/th in th^2, exact to round-off below 1e-2
        # rad (next terms ~th^6/46080) and far cheaper than sin and cos every step
        s = th2
        cw = 1.0 - s * (0.125 - s * (1.0 / 384.0))
        s = (0.5 - s * (1.0 / 48.0 - s * (1.0 / 3840.0))) * dt
    else:
        th = sqrt(th2)
        cw = cos(0.5 * th)
        s = sin(0.5 * th) / (th / dt)
    ex = wx * s; ey = wy * s; ez = wz * s
    if body_frame:
        q[0] = qw * cw - qx * ex - qy * ey - qz * ez
        q[1] = qw * ex + qx * cw + qy * ez - qz * ey
        q[2] = qw * ey - qx * ez + qy * cw + qz * ex
        q[3] = qw * ez + qx * ey - qy * ex + qz * cw
    else:
        q[0] = cw * qw - ex * qx - ey * qy - ez * qz
        q[1] = cw * qx + ex * qw + ey * qz - ez * qy
        q[2] = cw * qy - ex * qz + ey * qw + ez * qx
        q[3] = cw * qz + ex * qy - ey * qx + ez * qw
    if renormalise:
        nq = 1.0 / sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        q[0] *= nq; q[1] *= nq; q[2] *= nq; q[3] *= nq


# final: the step's cdef methods are then called directly, not through the vtable, so the
# compiler can inline them into the OpenMP loops
@cython.final
cdef class Engine:
    # --- sizes and settings
    cdef public int n, pair_kernel, nthreads, nwalls
    cdef public bint isotropic       # isotropic inertia: spin stepped in the world frame
    cdef public bint clump           # bodies are clumps of member spheres (the broad phase lists members)
    cdef public bint pair_cached     # the pair kernel keeps a certificate per pair (tablets)
    cdef int stage[MAXSTAGES]
    cdef public int nstages
    cdef public double dt, skin, omega, drum_angle, drum_radius, sphere_radius
    cdef double drum_r_star      # sphere against the concave drum wall: 1/R* = 1/r - 1/R_drum
    cdef public double depth_limit, speed_limit2
    cdef public long long step
    cdef public int rebuilds
    cdef TabletShape tshape
    cdef double gravity[3]
    cdef double bound_radius
    cdef NormalLaw normal_law
    cdef TangentLaw pair_tangent, wall_tangent
    # --- walls
    cdef int wall_kind[MAXWALLS]
    cdef int wall_kernel[MAXWALLS]
    cdef int wall_moves[MAXWALLS]
    cdef double wall_point[MAXWALLS][3]
    cdef double wall_normal[MAXWALLS][3]
    # --- multi-sphere clumps (clump only; empty otherwise).  The members are the
    # broad phase's particles: the neighbour list, the pair history and the wall history
    # are per member; forces and torques go to the parent body (standard clump DEM).
    cdef public int nmembers
    cdef double[:, ::1] moff, mpos, mpos_built   # body-frame offset; world position now and at the last build
    cdef int[::1] mbody                          # parent body of each member
    cdef unsigned char[::1] mfixed
    # --- what the broad phase lists: bodies (spheres, tablets) or members (clumps)
    cdef int bp_n
    cdef double bp_radius
    cdef double[:, ::1] bp_pos, bp_built
    cdef unsigned char[::1] bp_fixed
    # --- particle state (SoA, owned by Python)
    cdef double[:, ::1] pos, vel, omb, omw, domega, quat, rot, inertia, inv_inertia, ft, pos_built
    cdef double[::1] mass, inv_mass
    cdef unsigned char[::1] fixed
    cdef double[:, :, ::1] ft_extra          # per-thread force/torque for threads >= 1
    # --- neighbour list and pair history (sized to the pair count)
    cdef public int npairs, capacity
    cdef int[::1] pair_i, pair_j, old_i, old_j
    cdef double[::1] h_dmax, h_tstar, o_dmax, o_tstar
    cdef double[:, ::1] h_T, h_hint, o_T, o_hint
    cdef double[:, ::1] h_cert, o_cert     # tablet pairs: narrow-phase certificate (TT_CACHE)
    cdef double[:, ::1] h_plb, o_plb       # and its kept piece bounds (TT_PIECE_ROW; read at renewals)
    cdef signed char[::1] h_dir, o_dir
    # dry pairs proven apart wait out their gap: pair k is skipped while the motion budget
    # (a bound on how far any pair has closed since the run's start) is below h_skip[k]
    cdef double[::1] h_skip
    cdef int[::1] active                    # this step's pairs to evaluate
    # tablets: the step's touching pairs and their contacts, in pair order (thread t's in
    # its share's slots), so their forces run as a loop of their own after the narrow phase
    cdef int[::1] touched
    cdef object cbuf_store
    cdef Contact* cbuf
    cdef public double motion               # the budget [m], from 0 at each advance()
    cdef double rot_reach                   # the drift's lever for a turn (tablets: bounding radius)
    cdef double[:, ::1] vmax2_t, wmax2_t    # per thread, this step: largest |v|^2, |omega|^2
    cdef public long long pair_evals        # listed pairs evaluated, summed over steps
    cdef long long[:, ::1] evals_t          # this step's, per thread (THREAD_PAD rows)
    cdef int[::1] pair_split                # thread t's pairs: [pair_split[t], pair_split[t + 1])
    cdef public bint wait_apart             # 0: every listed pair every step (tests compare)
    # --- wall history, (N, nwalls)
    cdef double[:, ::1] w_dmax, w_tstar
    cdef unsigned char[::1] wall_near        # per body: bit w set if wall w may touch before the next build
    cdef double[:, :, ::1] w_T
    cdef signed char[:, ::1] w_dir
    # --- per-thread reductions
    cdef long long[:, ::1] counts_t
    # the per-thread tallies are rows of THREAD_PAD entries ([tid, 0]): side by side, two
    # threads' entries would share a cache line, which then moves between the cores at
    # every contact (false sharing)
    cdef double[:, ::1] maxdepth_t, maxdisp_t
    cdef int[:, ::1] bad_t
    cdef public int fail_status, fail_particle
    cdef public double fail_value
    cdef int need_rebuild
    # --- liquid bridges: allocated only when the scene has [liquid] (liquid_on, fixed
    # at construction); a dry engine holds empty arrays and never calls the liquid code
    cdef public bint liquid_on, liquid_walls
    cdef LiquidLaw liquid
    cdef public double liquid_reach          # rupture gap added to the list cutoff; 0 dry
    cdef public long long liquid_stage_runs  # steps in which stage 3b ran
    cdef public int liquid_capacity          # pair slots of bridge state (0 dry)
    cdef signed char[::1] l_on, lo_on        # bridge alive, per pair (+ rebuild spare)
    cdef double[:, ::1] l_hint, lo_hint      # gap-search warm start (the dry hint stays untouched)
    cdef double[:, ::1] l_geo                # this step: normal(3), point(3), c_n, c_t
    cdef signed char[:, ::1] lw_on           # wall bridges (N, nwalls)
    cdef double[:, :, ::1] lw_geo
    cdef double[:, :, ::1] lq_ft             # dashpot forces per thread (nthreads, N, 6)
    cdef int[::1] lq_k                       # bridges per particle (mass split)
    cdef double[:, ::1] lq_diss_t            # energy taken by bridges, per thread [J]

    def __init__(self, dict p):
        """Engine from a plain dict of arrays and numbers built by `Simulation`."""
        cdef int k, w
        self.n = p["n"]
        self.pair_kernel = KERNELS[p["pair_kernel"]]
        if self.pair_kernel not in PAIR_KERNELS:
            raise ValueError(f"{p['pair_kernel']} is not a particle-particle kernel")
        self.isotropic = 1 if p["isotropic"] else 0
        self.pair_cached = self.pair_kernel == KERNEL_TABLET_TABLET
        self.nthreads = max(1, int(p["threads"]))
        self.dt = p["dt"]
        self.skin = p["skin"]
        self.bound_radius = p["bounding_radius"]
        self._set_shape(p["kernel_params"])
        for k in range(3):
            self.gravity[k] = p["gravity"][k]
        nl = p["normal"]
        self.normal_law.model = NORMAL_HERTZ if nl["model"] == "hertz" else NORMAL_WALTON_BRAUN
        self.normal_law.k1 = nl.get("k1", 0.0)
        self.normal_law.k2 = nl.get("k2", 0.0)
        self.normal_law.e_star = nl.get("e_star", 0.0)
        self.normal_law.beta = nl.get("beta", 0.0)
        self._set_tangent(0, p["pair_tangent"])
        self._set_tangent(1, p["wall_tangent"])
        self.omega = p.get("omega", 0.0)
        self.drum_angle = 0.0
        self.drum_radius = p.get("drum_radius", 0.0)
        self.drum_r_star = (1.0 / (1.0 / self.sphere_radius - 1.0 / self.drum_radius)
                            if self.sphere_radius > 0 and self.drum_radius > self.sphere_radius else 0.0)
        walls = p["walls"]
        self.nwalls = len(walls)
        if self.nwalls > MAXWALLS:
            raise ValueError("too many walls")
        for w in range(self.nwalls):
            kind, point, normal, moves, kernel = walls[w]
            self.wall_kind[w] = WALL_DRUM if kind == "drum" else WALL_PLANE
            self.wall_kernel[w] = KERNELS[kernel]
            if self.wall_kernel[w] in PAIR_KERNELS:
                raise ValueError(f"{kernel} is not a particle-wall kernel")
            self.wall_moves[w] = 1 if moves else 0
            for k in range(3):
                self.wall_point[w][k] = point[k]
                self.wall_normal[w][k] = normal[k]
        self.depth_limit = p["depth_limit"]
        self.speed_limit2 = p["speed_limit"] ** 2
        s = p["state"]
        self.pos = s["position"]; self.vel = s["velocity"]; self.omb = s["omega_body"]
        self.omw = s["omega_world"]; self.domega = s["domega"]; self.quat = s["orientation"]
        self.rot = s["rotation"]; self.inertia = s["inertia"]; self.ft = s["force_torque"]
        self.inv_inertia = 1.0 / np.asarray(s["inertia"], dtype=float) if self.n else np.zeros((0, 3))
        self.mass = s["mass"]; self.inv_mass = s["inv_mass"]; self.fixed = s["fixed"]
        self.pos_built = np.zeros((self.n, 3))
        if self.clump:
            off = np.asarray(p["kernel_params"]["members"], dtype=float).reshape(-1, 3)
            self.nmembers = self.n * len(off)
            self.moff = np.ascontiguousarray(np.tile(off, (self.n, 1))) if self.nmembers else np.zeros((0, 3))
            self.mbody = np.repeat(np.arange(self.n, dtype=np.int32), len(off))
            self.mfixed = np.repeat(np.asarray(s["fixed"], dtype=np.uint8), len(off))
            self.mpos = np.zeros((self.nmembers, 3))
            self.mpos_built = np.zeros((self.nmembers, 3))
            self.bp_n = self.nmembers; self.bp_radius = self.sphere_radius
            self.bp_pos = self.mpos; self.bp_built = self.mpos_built; self.bp_fixed = self.mfixed
        else:
            self.nmembers = 0
            self.bp_n = self.n; self.bp_radius = self.bound_radius
            self.bp_pos = self.pos; self.bp_built = self.pos_built; self.bp_fixed = self.fixed
        self.liquid_on = p.get("liquid") is not None
        if self.liquid_on and not PANCOAT_LIQUID:
            raise ValueError("this engine was built without the liquid model (PANCOAT_VARIANT=noliquid)")
        self.liquid_walls = 0
        self.liquid_reach = 0.0
        self.liquid_capacity = 0
        if self.liquid_on:
            self._init_liquid(p["liquid"])
        self.set_threads(self.nthreads)
        nw = max(self.nwalls, 1)
        nb = max(self.bp_n, 1)     # wall history per body, or per member for clumps
        self.w_dmax = np.zeros((nb, nw)); self.w_tstar = np.zeros((nb, nw))
        self.w_T = np.zeros((nb, nw, 3)); self.w_dir = np.zeros((nb, nw), dtype=np.int8)
        self.wall_near = np.zeros(max(self.n, 1), dtype=np.uint8)
        self._allocate_pairs(max(16, int(p.get("pairs_per_particle", 8)) * self.bp_n))
        self.step = 0
        self.pair_evals = 0
        self.wait_apart = 1
        # (a turn moves the surface of all but a sphere; clumps evaluate every pair)
        self.rot_reach = 0.0 if self.isotropic else self.bound_radius
        self.rebuilds = 0
        self.need_rebuild = 1
        for k in range(self.n):
            quat_to_rot(&self.quat[k, 0], &self.rot[k, 0])
        self._omega_world_all()
        if self.clump:
            self._place_members()
        self._set_stages(p["stages"])

    def _set_shape(self, dict kp):
        """The kernel struct of the particle shape (core/shapes.py kernel_params): the
        pair kernel says which one it is."""
        self.clump = 1 if "members" in kp else 0
        self.sphere_radius = kp.get("radius", 0.0)
        if self.pair_kernel == KERNEL_TABLET_TABLET:
            self.tshape.R1 = kp["R1"]; self.tshape.R2 = kp["R2"]; self.tshape.Z = kp["Z"]
            self.tshape.rim_radius = kp["rim_radius"]; self.tshape.half_edge = kp["half_edge"]
            self.tshape.half_center = kp["half_center"]; self.tshape.cos_beta = kp["cos_beta"]
            self.tshape.sin_alpha = kp["sin_alpha"]; self.tshape.bounding_radius = kp["bounding_radius"]
            self.tshape.flat = kp["flat"]
            tablet_shape_finish(&self.tshape)

    def _set_stages(self, names):
        """The step's stages, in order (core/stages.py builds them from the scene).  The
        list must fit this engine: one contacts stage, of the scene's kind (the liquid
        ones only with [liquid], the member ones only for clumps), then integrate and
        end_of_step last."""
        codes = [STAGES[name] for name in names]
        contacts = [c for c in codes if c in (STAGE_CONTACTS_DRY, STAGE_CONTACTS_WET, STAGE_CONTACTS_MEMBERS)]
        want = (STAGE_CONTACTS_MEMBERS if self.clump else
                STAGE_CONTACTS_WET if self.liquid_on else STAGE_CONTACTS_DRY)
        if (len(codes) > MAXSTAGES or contacts != [want] or STAGE_NEIGHBOURS not in codes
                or codes[len(codes) - 1] != STAGE_END_OF_STEP or STAGE_INTEGRATE not in codes
                or (STAGE_LIQUID_DASHPOTS in codes) != bool(self.liquid_on)
                or (STAGE_PLACE_MEMBERS in codes) != bool(self.clump)):
            raise ValueError(f"the stage list {list(names)} does not fit this scene's engine")
        self.nstages = len(codes)
        for k in range(self.nstages):
            self.stage[k] = codes[k]

    @property
    def stages(self):
        """The names of the stages each step runs, in order."""
        names = {code: name for name, code in STAGES.items()}
        return tuple(names[self.stage[k]] for k in range(self.nstages))

    @property
    def kernels(self):
        """(particle-particle kernel, (kernel of each wall, ...)) by name."""
        names = {code: name for name, code in KERNELS.items()}
        return names[self.pair_kernel], tuple(names[self.wall_kernel[w]] for w in range(self.nwalls))

    def set_threads(self, int nthreads):
        """Per-thread buffers for `nthreads` OpenMP threads (results are deterministic
        for a given thread count: each thread sums its own forces, reduced in order)."""
        self.nthreads = max(1, nthreads)
        self.ft_extra = np.zeros((max(self.nthreads - 1, 1), max(self.n, 1), 6))
        self.counts_t = np.zeros((self.nthreads, THREAD_PAD), dtype=np.int64)
        self.maxdepth_t = np.zeros((self.nthreads, THREAD_PAD))
        self.maxdisp_t = np.zeros((self.nthreads, THREAD_PAD))
        self.bad_t = np.full((self.nthreads, 2 * THREAD_PAD), -1, dtype=np.int32)
        self.vmax2_t = np.zeros((self.nthreads, THREAD_PAD))
        self.evals_t = np.zeros((self.nthreads, THREAD_PAD), dtype=np.int64)
        self.pair_split = np.zeros(self.nthreads + 1, dtype=np.int32)
        self.need_rebuild = 1        # (the split is per thread count: a build makes it)
        self.wmax2_t = np.zeros((self.nthreads, THREAD_PAD))
        if self.liquid_on:
            self.lq_ft = np.zeros((self.nthreads, max(self.n, 1), 6))
            self.lq_diss_t = np.zeros((self.nthreads, THREAD_PAD))

    cdef void _set_tangent(self, int which, dict d):
        cdef TangentLaw* law = &self.pair_tangent if which == 0 else &self.wall_tangent
        law.model = TANGENT_WALTON if d["model"] == "walton" else TANGENT_NONE
        law.mu = d["mu"]
        law.K0 = d.get("K0", 0.0)
        law.k0_factor = d.get("k0_factor", 0.0)

    def _allocate_pairs(self, int capacity):
        """(Re)allocate the pair list and its history, keeping what is there."""
        cdef int m = self.npairs if self.capacity > 0 else 0
        new = dict(i=np.zeros(capacity, np.int32), j=np.zeros(capacity, np.int32),
                   dmax=np.zeros(capacity), tstar=np.zeros(capacity), T=np.zeros((capacity, 3)),
                   hint=np.zeros((capacity, 3)), dir=np.zeros(capacity, np.int8))
        if m > 0:
            new["i"][:m] = self.pair_i[:m]; new["j"][:m] = self.pair_j[:m]
            new["dmax"][:m] = self.h_dmax[:m]; new["tstar"][:m] = self.h_tstar[:m]
            new["T"][:m] = self.h_T[:m]; new["hint"][:m] = self.h_hint[:m]; new["dir"][:m] = self.h_dir[:m]
        self.pair_i = new["i"]; self.pair_j = new["j"]; self.h_dmax = new["dmax"]
        self.h_tstar = new["tstar"]; self.h_T = new["T"]; self.h_hint = new["hint"]; self.h_dir = new["dir"]
        # certificates depend only on the pair's pose, so they are carried like the history
        # (a rebuild or a growth then changes nothing in the trajectory)
        cert = np.zeros((capacity if self.pair_cached else 1, TT_CACHE))
        plb = np.zeros((capacity if self.pair_cached else 1, TT_PIECE_ROW))
        if m > 0 and self.pair_cached:
            cert[:m] = self.h_cert[:m]
            plb[:m] = self.h_plb[:m]
        self.h_cert = cert
        self.o_cert = np.zeros_like(cert)
        self.h_plb = plb
        self.o_plb = np.zeros_like(plb)
        self.old_i = np.zeros(capacity, np.int32); self.old_j = np.zeros(capacity, np.int32)
        self.o_dmax = np.zeros(capacity); self.o_tstar = np.zeros(capacity)
        self.o_T = np.zeros((capacity, 3)); self.o_hint = np.zeros((capacity, 3))
        self.o_dir = np.zeros(capacity, np.int8)
        self.h_skip = np.zeros(capacity)     # 0: evaluate at the next step
        self.active = np.zeros(capacity, np.int32)
        self.touched = np.zeros(capacity, np.int32)
        self.cbuf_store = np.zeros((capacity if self.pair_cached else 1) * sizeof(Contact), np.uint8)
        cdef unsigned char[::1] cb = self.cbuf_store
        self.cbuf = <Contact*>&cb[0]
        self.capacity = capacity
        self.npairs = m
        if self.liquid_on:
            self._allocate_liquid_pairs(capacity, m)

    # ------------------------------------------------------------------ broad phase
    cdef void _keep_pairs(self, int count, bint save) noexcept nogil:
        """Copy the first `count` pairs and their history into the spare buffers (save)
        or back from them (restore)."""
        cdef int p, k
        if save:
            for p in range(count):
                self.old_i[p] = self.pair_i[p]; self.old_j[p] = self.pair_j[p]
                self.o_dmax[p] = self.h_dmax[p]; self.o_tstar[p] = self.h_tstar[p]
                self.o_dir[p] = self.h_dir[p]
                for k in range(3):
                    self.o_T[p, k] = self.h_T[p, k]; self.o_hint[p, k] = self.h_hint[p, k]
            if self.pair_cached:
                for p in range(count):
                    for k in range(TT_CACHE):
                        self.o_cert[p, k] = self.h_cert[p, k]
                    for k in range(TT_PIECE_ROW):
                        self.o_plb[p, k] = self.h_plb[p, k]
            if PANCOAT_LIQUID and self.liquid_on:
                for p in range(count):
                    self.lo_on[p] = self.l_on[p]
                    for k in range(3):
                        self.lo_hint[p, k] = self.l_hint[p, k]
        else:
            for p in range(count):
                self.pair_i[p] = self.old_i[p]; self.pair_j[p] = self.old_j[p]
                self.h_dmax[p] = self.o_dmax[p]; self.h_tstar[p] = self.o_tstar[p]
                self.h_dir[p] = self.o_dir[p]
                for k in range(3):
                    self.h_T[p, k] = self.o_T[p, k]; self.h_hint[p, k] = self.o_hint[p, k]
            if self.pair_cached:
                for p in range(count):
                    for k in range(TT_CACHE):
                        self.h_cert[p, k] = self.o_cert[p, k]
                    for k in range(TT_PIECE_ROW):
                        self.h_plb[p, k] = self.o_plb[p, k]
            if PANCOAT_LIQUID and self.liquid_on:
                for p in range(count):
                    self.l_on[p] = self.lo_on[p]
                    for k in range(3):
                        self.l_hint[p, k] = self.lo_hint[p, k]

    cdef int _rebuild(self) noexcept nogil:
        """Cell list -> sorted Verlet pair list; history carried over by a merge on (i, j).
        Lists bodies, or for clumps members (pairs within one body left out)."""
        cdef int n = self.bp_n, i, j, k, a, b, c, cx, cy, cz, nx, ny, nz, ncell, cell, m, start, q, t
        cdef int old_n, p, ii, jj
        cdef double lo[3]
        cdef double hi[3]
        cdef double cs, cut, dx, dy, dz
        cdef int* head
        cdef int* nxt
        cdef int* cidx
        if n < 2:
            self.npairs = 0
            self._near_walls()
            return 0
        for k in range(3):
            lo[k] = self.bp_pos[0, k]; hi[k] = self.bp_pos[0, k]
        for i in range(n):
            for k in range(3):
                if self.bp_pos[i, k] < lo[k]: lo[k] = self.bp_pos[i, k]
                if self.bp_pos[i, k] > hi[k]: hi[k] = self.bp_pos[i, k]
        cut = 2.0 * self.bp_radius + self.skin + self.liquid_reach
        cs = cut
        nx = <int>((hi[0] - lo[0]) / cs) + 1
        ny = <int>((hi[1] - lo[1]) / cs) + 1
        nz = <int>((hi[2] - lo[2]) / cs) + 1
        # a scattered scene must not make a huge grid: coarsen until cells <= 8 N
        while <double>nx * ny * nz > 8.0 * n + 64:
            cs *= 1.5
            nx = <int>((hi[0] - lo[0]) / cs) + 1
            ny = <int>((hi[1] - lo[1]) / cs) + 1
            nz = <int>((hi[2] - lo[2]) / cs) + 1
        ncell = nx * ny * nz
        head = <int*>malloc(ncell * sizeof(int))
        nxt = <int*>malloc(n * sizeof(int))
        cidx = <int*>malloc(n * sizeof(int))
        for c in range(ncell):
            head[c] = -1
        # insert in descending order so each cell's chain is ascending in index
        for i in range(n - 1, -1, -1):
            cx = <int>((self.bp_pos[i, 0] - lo[0]) / cs)
            cy = <int>((self.bp_pos[i, 1] - lo[1]) / cs)
            cz = <int>((self.bp_pos[i, 2] - lo[2]) / cs)
            cell = (cz * ny + cy) * nx + cx
            cidx[i] = cell
            nxt[i] = head[cell]
            head[cell] = i
        # keep the old list for the history merge
        old_n = self.npairs
        self._keep_pairs(old_n, True)
        m = 0
        q = 0
        for i in range(n):
            cell = cidx[i]
            cx = cell % nx; cy = (cell // nx) % ny; cz = cell // (nx * ny)
            start = m
            for c in range(-1, 2):
                if cz + c < 0 or cz + c >= nz: continue
                for b in range(-1, 2):
                    if cy + b < 0 or cy + b >= ny: continue
                    for a in range(-1, 2):
                        if cx + a < 0 or cx + a >= nx: continue
                        j = head[((cz + c) * ny + cy + b) * nx + cx + a]
                        while j != -1:
                            if j > i and not (self.bp_fixed[i] and self.bp_fixed[j]) and not (
                                    self.clump and self.mbody[i] == self.mbody[j]):
                                dx = self.bp_pos[j, 0] - self.bp_pos[i, 0]
                                dy = self.bp_pos[j, 1] - self.bp_pos[i, 1]
                                dz = self.bp_pos[j, 2] - self.bp_pos[i, 2]
                                if dx * dx + dy * dy + dz * dz < cut * cut:
                                    if m >= self.capacity:
                                        free(head); free(nxt); free(cidx)
                                        # restore the old list so history is not lost
                                        self._keep_pairs(old_n, False)
                                        self.npairs = old_n
                                        return STATUS_GROW
                                    self.pair_i[m] = i
                                    self.pair_j[m] = j
                                    m += 1
                            j = nxt[j]
            # sort this particle's partners (short runs: insertion sort)
            for a in range(start + 1, m):
                jj = self.pair_j[a]
                b = a - 1
                while b >= start and self.pair_j[b] > jj:
                    self.pair_j[b + 1] = self.pair_j[b]
                    b -= 1
                self.pair_j[b + 1] = jj
            # merge history: the old list is sorted by (i, j) too
            for a in range(start, m):
                jj = self.pair_j[a]
                while q < old_n and (self.old_i[q] < i or (self.old_i[q] == i and self.old_j[q] < jj)):
                    q += 1
                if q < old_n and self.old_i[q] == i and self.old_j[q] == jj:
                    self.h_dmax[a] = self.o_dmax[q]; self.h_tstar[a] = self.o_tstar[q]
                    self.h_dir[a] = self.o_dir[q]
                    for k in range(3):
                        self.h_T[a, k] = self.o_T[q, k]; self.h_hint[a, k] = self.o_hint[q, k]
                    if self.pair_cached:
                        for k in range(TT_CACHE):
                            self.h_cert[a, k] = self.o_cert[q, k]
                        for k in range(TT_PIECE_ROW):
                            self.h_plb[a, k] = self.o_plb[q, k]
                    if PANCOAT_LIQUID and self.liquid_on:
                        self.l_on[a] = self.lo_on[q]
                        for k in range(3):
                            self.l_hint[a, k] = self.lo_hint[q, k]
                else:
                    self.h_dmax[a] = 0.0; self.h_tstar[a] = 0.0; self.h_dir[a] = 0
                    for k in range(3):
                        self.h_T[a, k] = 0.0; self.h_hint[a, k] = 0.0
                    if self.pair_cached:
                        self.h_cert[a, 0] = 0.0
                    if PANCOAT_LIQUID and self.liquid_on:
                        self.l_on[a] = 0
                        for k in range(3):
                            self.l_hint[a, k] = 0.0
        self.npairs = m
        for a in range(m):
            self.h_skip[a] = 0.0        # the waits refer to the old list: all pairs again
        for i in range(n):
            for k in range(3):
                self.bp_built[i, k] = self.bp_pos[i, k]
        free(head); free(nxt); free(cidx)
        self._near_walls()
        self._split_pairs()
        self.rebuilds += 1
        return STATUS_OK

    cdef void _split_pairs(self) noexcept nogil:
        """Where each thread's contiguous share of the pair list starts (pair_split[t]),
        so that the shares carry equal work: a touching pair (force, certificate) costs
        about four listed pairs that are apart.  Taken at each build from the history
        merged into the new list, so it is deterministic; halves of equal length came
        out 5-8 % apart in time."""
        cdef int k, t = 1, nth = self.nthreads
        cdef double total = 0.0, acc = 0.0
        self.pair_split[0] = 0
        for k in range(self.npairs):
            total += 1.0 + 3.0 * (self.h_dmax[k] != 0.0)
        for k in range(self.npairs):
            while t < nth and acc >= total * t / nth:
                self.pair_split[t] = k
                t += 1
            acc += 1.0 + 3.0 * (self.h_dmax[k] != 0.0)
        while t <= nth:
            self.pair_split[t] = self.npairs
            t += 1
        self.pair_split[nth] = self.npairs

    cdef void _near_walls(self) noexcept nogil:
        """The walls' counterpart of the pair list: bit w of wall_near[i] is set when wall w
        is within the bounding radius plus the skin of body i's position now.  Until the
        next build no body moves more than skin/2, so an unset bit is a wall that
        _wall_contact would reject; the dry step skips it (most bodies touch no wall).  A
        dropped wall's history is cleared, as a rejected contact's would be.  Clumps and
        the wet step, whose wall bridges reach farther, test every wall."""
        cdef int i, w
        cdef unsigned char m
        cdef double h, reach, inner
        if self.clump:
            return
        reach = self.bound_radius + self.skin
        inner = self.drum_radius - reach
        for i in range(self.n):
            m = 0
            if not self.fixed[i]:
                for w in range(self.nwalls):
                    if self.wall_kind[w] == WALL_PLANE:
                        h = ((self.pos[i, 0] - self.wall_point[w][0]) * self.wall_normal[w][0]
                             + (self.pos[i, 1] - self.wall_point[w][1]) * self.wall_normal[w][1]
                             + (self.pos[i, 2] - self.wall_point[w][2]) * self.wall_normal[w][2])
                        if h < reach:
                            m |= <unsigned char>(1 << w)
                    elif inner <= 0.0 or self.pos[i, 0] * self.pos[i, 0] + self.pos[i, 2] * self.pos[i, 2] > inner * inner:
                        m |= <unsigned char>(1 << w)
                    if not (m & (1 << w)):
                        self._clear_wall_history(i, w)
            self.wall_near[i] = m

    # ------------------------------------------------------------------ contacts
    cdef inline void _lever(self, int i, const double* p, double* r) noexcept nogil:
        """r = p - x_i, the lever of world point p about particle i's centre."""
        cdef const double* x = &self.pos[i, 0]
        r[0] = p[0] - x[0]; r[1] = p[1] - x[1]; r[2] = p[2] - x[2]

    cdef inline void _accumulate(self, int tid, int i, const double* f, const double* p) noexcept nogil:
        """Force f acting at world point p on particle i, into thread tid's buffer."""
        cdef double r[3]
        self._lever(i, p, r)
        self._accumulate_at(tid, i, f, r)

    cdef inline void _accumulate_at(self, int tid, int i, const double* f, const double* r) noexcept nogil:
        """Force f acting at lever r (from _lever) on particle i, into thread tid's buffer."""
        # (row pointers: the compiler cannot hoist a memoryview's base and stride past the
        # stores, so each indexed access would reload them)
        cdef double rx = r[0], ry = r[1], rz = r[2]
        cdef double* o
        if tid == 0:
            o = &self.ft[i, 0]
        else:
            o = &self.ft_extra[tid - 1, i, 0]
        o[0] += f[0]; o[1] += f[1]; o[2] += f[2]
        o[3] += ry * f[2] - rz * f[1]
        o[4] += rz * f[0] - rx * f[2]
        o[5] += rx * f[1] - ry * f[0]

    cdef inline void _surface_velocity(self, int i, const double* p, double* v) noexcept nogil:
        cdef double r[3]
        self._lever(i, p, r)
        self._velocity_at(i, r, v)

    cdef inline void _velocity_at(self, int i, const double* r, double* v) noexcept nogil:
        """Velocity of particle i's material point at lever r: u + omega x r."""
        cdef const double* u = &self.vel[i, 0]
        cdef const double* w = &self.omw[i, 0]
        cdef double rx = r[0], ry = r[1], rz = r[2]
        cdef double wx = w[0], wy = w[1], wz = w[2]
        v[0] = u[0] + wy * rz - wz * ry
        v[1] = u[1] + wz * rx - wx * rz
        v[2] = u[2] + wx * ry - wy * rx

    cdef inline double _normal_force(self, const Contact* c, double v_approach, double r_star,
                                     double m_star, double* dmax, double* k_normal) noexcept nogil:
        if self.normal_law.model == NORMAL_WALTON_BRAUN:
            k_normal[0] = self.normal_law.k1
            return walton_braun_force(c.depth, dmax, &self.normal_law)
        return hertz_force(c.depth, v_approach, r_star, m_star, &self.normal_law, k_normal)

    cdef inline bint _apart_by_bounds(self, int i, int j, Contact* c) noexcept nogil:
        """The bounding-sphere test of pair (i, j): 1 with c.depth = minus the bounding
        spheres' gap when they do not overlap."""
        cdef double dx, dy, dz, dd, rr
        dx = self.pos[j, 0] - self.pos[i, 0]
        dy = self.pos[j, 1] - self.pos[i, 1]
        dz = self.pos[j, 2] - self.pos[i, 2]
        rr = 2.0 * self.bound_radius
        dd = dx * dx + dy * dy + dz * dz
        if dd < rr * rr:
            return 0
        c.depth = rr - sqrt(dd)
        return 1

    cdef inline bint _tablet_pair_contact(self, int k, Contact* c) noexcept nogil:
        """Narrow phase of listed tablet pair k, with its certificate."""
        cdef int i = self.pair_i[k], j = self.pair_j[k]
        if self._apart_by_bounds(i, j, c):
            return 0
        return tablet_tablet_cached(&self.tshape, &self.pos[i, 0], &self.rot[i, 0],
                                    &self.pos[j, 0], &self.rot[j, 0], &self.h_hint[k, 0],
                                    &self.h_cert[k, 0], &self.h_plb[k, 0], c)

    cdef inline bint _sphere_pair_contact(self, int k, Contact* c) noexcept nogil:
        cdef int i = self.pair_i[k], j = self.pair_j[k]
        if self._apart_by_bounds(i, j, c):
            return 0
        return sphere_sphere(self.sphere_radius, &self.pos[i, 0],
                             self.sphere_radius, &self.pos[j, 0], c)

    cdef inline bint _pair_contact(self, int k, Contact* c) noexcept nogil:
        """Narrow phase of listed pair k: the contact table's particle-particle kernel."""
        if self.pair_kernel == KERNEL_TABLET_TABLET:
            return self._tablet_pair_contact(k, c)
        return self._sphere_pair_contact(k, c)

    cdef inline bint _pair_gap(self, int k, Contact* g) noexcept nogil:
        """Listed pair k's geometry also when apart, for its live bridge: 1 with g filled
        (depth = -gap) when the gap is within the rupture distance's search, else 0.
        The same kernels as the dry contact; the tablets' gap search is warm-started from
        the bridge's own hint, so the dry history is untouched."""
        cdef int i = self.pair_i[k], j = self.pair_j[k]
        cdef double dx, dy, dz, rr
        if self.pair_kernel == KERNEL_TABLET_TABLET:
            dx = self.pos[j, 0] - self.pos[i, 0]
            dy = self.pos[j, 1] - self.pos[i, 1]
            dz = self.pos[j, 2] - self.pos[i, 2]
            rr = 2.0 * self.bound_radius + self.liquid.rupture
            if dx * dx + dy * dy + dz * dz >= rr * rr:
                return 0
            tablet_tablet_ex(&self.tshape, &self.pos[i, 0], &self.rot[i, 0],
                             &self.pos[j, 0], &self.rot[j, 0], &self.l_hint[k, 0], g,
                             self.liquid.rupture)
            return g.depth >= -self.liquid.rupture
        sphere_sphere(self.sphere_radius, &self.pos[i, 0], self.sphere_radius, &self.pos[j, 0], g, 1)
        return 1

    cdef inline void _pair_force(self, int k, int tid, int i, int j, const Contact* c,
                                 double r_star, double m_star) noexcept nogil:
        """The contact force between bodies i and j at c (normal law, Walton tangential
        history in pair slot k), on both: -fn n + T on i, the opposite on j.  The two
        levers are taken once, for the velocities and the torques."""
        cdef double ra[3]
        cdef double rb[3]
        cdef double va[3]
        cdef double vb[3]
        cdef double vrel[3]
        cdef double f[3]
        cdef double fn, kn, vn
        self._lever(i, c.point, ra)
        self._lever(j, c.point, rb)
        self._velocity_at(i, ra, va)
        self._velocity_at(j, rb, vb)
        vrel[0] = vb[0] - va[0]; vrel[1] = vb[1] - va[1]; vrel[2] = vb[2] - va[2]
        vn = -(vrel[0] * c.normal[0] + vrel[1] * c.normal[1] + vrel[2] * c.normal[2])
        fn = self._normal_force(c, vn, r_star, m_star, &self.h_dmax[k], &kn)
        walton_tangential(c.normal, vrel, self.dt, fn, kn, &self.pair_tangent,
                          &self.h_T[k, 0], &self.h_tstar[k], &self.h_dir[k])
        f[0] = -fn * c.normal[0] + self.h_T[k, 0]
        f[1] = -fn * c.normal[1] + self.h_T[k, 1]
        f[2] = -fn * c.normal[2] + self.h_T[k, 2]
        self._accumulate_at(tid, i, f, ra)
        f[0] = -f[0]; f[1] = -f[1]; f[2] = -f[2]
        self._accumulate_at(tid, j, f, rb)

    cdef inline void _clear_pair_history(self, int k) noexcept nogil:
        if self.h_dmax[k] != 0.0:
            self.h_dmax[k] = 0.0; self.h_tstar[k] = 0.0; self.h_dir[k] = 0
            self.h_T[k, 0] = 0.0; self.h_T[k, 1] = 0.0; self.h_T[k, 2] = 0.0

    cdef inline void _pair_response(self, int k, int tid, bint touching, const Contact* c) noexcept nogil:
        """Pair k's contact force on both bodies, or its history cleared when apart."""
        cdef int i = self.pair_i[k], j = self.pair_j[k]
        cdef double r_star, m_star
        if not touching:
            self._clear_pair_history(k)
            return
        if PANCOAT_GUARD_OVERLAP and c.depth > self.maxdepth_t[tid, 0]:
            self.maxdepth_t[tid, 0] = c.depth
        self.counts_t[tid, c.pair_class] += 1
        # (one call site, so the compiler can take the force law in line)
        r_star = 0.0; m_star = 0.0
        if self.normal_law.model == NORMAL_HERTZ:
            r_star = 0.5 * self.sphere_radius
            m_star = 1.0 / (self.inv_mass[i] + self.inv_mass[j])
        self._pair_force(k, tid, i, j, c, r_star, m_star)

    # The step runs _pair_sphere or the tablet pairs and _walls (dry) or _pair_wet/_walls_wet
    # (the scene has [liquid]), chosen once per step: a call into the liquid code, even one
    # never taken, keeps each Contact in memory and cost a dry sphere step 2.5 % (against
    # the liquid-free build, PANCOAT_VARIANT=noliquid).
    # The dry pairs of each shape have a function of their own: sharing one, the spheres
    # paid for the tablet kernel's registers and stack (3 % of a sphere step).
    cdef void _pair_sphere(self, int k, int tid) noexcept nogil:
        """Dry sphere pair k (see _pair_settle)."""
        cdef Contact c
        self._pair_settle(k, tid, self._sphere_pair_contact(k, &c), &c)

    # (dry tablet pairs: _dry_contacts runs _tablet_pair_contact, then _pair_apart or,
    # in a loop of their own, _pair_response)

    cdef inline void _pair_apart(self, int k, const Contact* c) noexcept nogil:
        """A dry pair found apart: its history cleared, and its wait.  The kernels' depth
        is then <= -gap (exact, or a bound), and the pair cannot close before the budget
        has grown by that gap."""
        self._clear_pair_history(k)
        if c.depth < 0.0 and self.wait_apart:
            # (the 1e-12 bounding radii cover the rounding of the gap and of the budget)
            self.h_skip[k] = self.motion - c.depth - 1e-12 * self.bound_radius

    cdef inline void _pair_settle(self, int k, int tid, bint touching, const Contact* c) noexcept nogil:
        """A dry pair's force, or its wait (_pair_apart)."""
        if touching:
            self._pair_response(k, tid, 1, c)
        else:
            self._pair_apart(k, c)

    cdef void _pair_wet(self, int k, int tid) noexcept nogil:
        cdef Contact c
        cdef bint touching = self._pair_contact(k, &c)
        self._pair_liquid(k, tid, touching, &c)
        self._pair_response(k, tid, touching, &c)

    cdef inline bint _wall_kernel(self, int w, const double* x, const double* R, Contact* c,
                                  bint apart) noexcept nogil:
        """A body (or clump member) at x, turned by R, against wall w: the contact table's
        kernel for that wall.  apart = 1 fills the contact also when apart, for the
        liquid bridges (depth = -gap)."""
        cdef int kern = self.wall_kernel[w]
        if kern == KERNEL_TABLET_PLANE:
            return tablet_plane(&self.tshape, x, R, self.wall_point[w], self.wall_normal[w], c, apart)
        if kern == KERNEL_TABLET_DRUM:
            if apart:
                return tablet_drum_ex(&self.tshape, x, R, self.drum_radius, c, self.liquid.rupture)
            return tablet_drum(&self.tshape, x, R, self.drum_radius, c)
        if kern == KERNEL_SPHERE_PLANE:
            return sphere_plane(self.sphere_radius, x, self.wall_point[w], self.wall_normal[w], c, apart)
        return sphere_drum(self.sphere_radius, x, self.drum_radius, c, apart)

    cdef inline bint _wall_reach(self, int w, const double* x, double reach) noexcept nogil:
        """Whether a body of bounding radius `reach` at x may touch wall w (the cheap
        reject before its kernel)."""
        cdef double radial2
        if self.wall_kind[w] == WALL_PLANE:
            return ((x[0] - self.wall_point[w][0]) * self.wall_normal[w][0]
                    + (x[1] - self.wall_point[w][1]) * self.wall_normal[w][1]
                    + (x[2] - self.wall_point[w][2]) * self.wall_normal[w][2]) < reach
        radial2 = x[0] * x[0] + x[2] * x[2]
        return radial2 > (self.drum_radius - reach) * (self.drum_radius - reach)

    cdef inline bint _wall_contact(self, int i, int w, Contact* c, double* r_star) noexcept nogil:
        """Particle i against wall w (the table's kernel, after a bounding-sphere reject);
        r_star is the radius the Hertz law uses there (spheres: r on a plane, and
        1/R* = 1/r - 1/R_drum on the concave drum, docs/physics.md §4)."""
        r_star[0] = self.sphere_radius if self.wall_kind[w] == WALL_PLANE else self.drum_r_star
        if self._wall_reach(w, &self.pos[i, 0], self.bound_radius):
            return self._wall_kernel(w, &self.pos[i, 0], &self.rot[i, 0], c, 0)
        return 0

    cdef inline void _wall_force(self, int h, int w, int tid, int i, const Contact* c,
                                 double r_star) noexcept nogil:
        """The force of wall w on body i at c (the wall's surface velocity included;
        history in wall slot h: the particle, or the clump member, that touches)."""
        cdef double r[3]
        cdef double vp[3]
        cdef double vw[3]
        cdef double vrel[3]
        cdef double f[3]
        cdef double fn, kn, vn
        self._lever(i, c.point, r)
        self._velocity_at(i, r, vp)
        if self.wall_moves[w]:
            # drum and end walls turn about +y: v = omega e_y x p
            vw[0] = self.omega * c.point[2]; vw[1] = 0.0; vw[2] = -self.omega * c.point[0]
        else:
            vw[0] = 0.0; vw[1] = 0.0; vw[2] = 0.0
        vrel[0] = vw[0] - vp[0]; vrel[1] = vw[1] - vp[1]; vrel[2] = vw[2] - vp[2]
        vn = -(vrel[0] * c.normal[0] + vrel[1] * c.normal[1] + vrel[2] * c.normal[2])
        fn = self._normal_force(c, vn, r_star, self.mass[i], &self.w_dmax[h, w], &kn)
        walton_tangential(c.normal, vrel, self.dt, fn, kn, &self.wall_tangent,
                          &self.w_T[h, w, 0], &self.w_tstar[h, w], &self.w_dir[h, w])
        f[0] = -fn * c.normal[0] + self.w_T[h, w, 0]
        f[1] = -fn * c.normal[1] + self.w_T[h, w, 1]
        f[2] = -fn * c.normal[2] + self.w_T[h, w, 2]
        self._accumulate_at(tid, i, f, r)

    cdef inline void _clear_wall_history(self, int h, int w) noexcept nogil:
        if self.w_dmax[h, w] != 0.0:
            self.w_dmax[h, w] = 0.0; self.w_tstar[h, w] = 0.0; self.w_dir[h, w] = 0
            self.w_T[h, w, 0] = 0.0; self.w_T[h, w, 1] = 0.0; self.w_T[h, w, 2] = 0.0

    cdef inline void _wall_response(self, int i, int w, int tid, bint touching, const Contact* c,
                                    double r_star) noexcept nogil:
        """The wall contact's force on particle i, or its history cleared when apart."""
        if not touching:
            self._clear_wall_history(i, w)
            return
        if PANCOAT_GUARD_OVERLAP and c.depth > self.maxdepth_t[tid, 0]:
            self.maxdepth_t[tid, 0] = c.depth
        self.counts_t[tid, 3 + (1 if c.pair_class != PAIR_PATCH_PATCH else 0)] += 1
        self._wall_force(i, w, tid, i, c, r_star)

    cdef void _walls(self, int i, int tid) noexcept nogil:
        cdef Contact c
        cdef double r_star
        cdef int w
        cdef bint touching
        cdef unsigned char near = self.wall_near[i]     # 0 for fixed bodies (_near_walls)
        if near == 0:
            return
        for w in range(self.nwalls):
            if near & (1 << w):
                # (the kernel first: C leaves the order of a call's arguments open, and
                # r_star passed beside the call that sets it could be read before)
                touching = self._wall_contact(i, w, &c, &r_star)
                self._wall_response(i, w, tid, touching, &c, r_star)

    cdef void _walls_wet(self, int i, int tid) noexcept nogil:
        cdef Contact c
        cdef double r_star
        cdef int w
        cdef bint touching
        if self.fixed[i]:
            return
        for w in range(self.nwalls):
            touching = self._wall_contact(i, w, &c, &r_star)
            if self.liquid_walls:
                self._wall_liquid(i, w, tid, touching, &c)
            self._wall_response(i, w, tid, touching, &c, r_star)

    # ------------------------------------------------------------------ clumps
    # Multi-sphere tablets (clump): every member is a sphere of radius sphere_radius
    # fixed in its body's frame.  Contacts are sphere kernels on members, with history
    # per member pair (the neighbour list) and per member and wall; the force acts on the
    # parent body at the contact point, so the lever arm is (point - body centre) and the
    # contact velocity is the parent's v + w x r.  Members touching count as patch-patch.
    cdef double _place_members(self) noexcept nogil:
        """World positions of all members from their bodies' poses (x + R off); returns
        the largest squared displacement of a member since the last list build."""
        cdef int a, i
        cdef double dx, dy, dz, dd, mx = 0.0
        cdef const double* R
        cdef const double* o
        cdef double* x
        for a in range(self.nmembers):
            i = self.mbody[a]
            R = &self.rot[i, 0]
            o = &self.moff[a, 0]
            x = &self.mpos[a, 0]
            x[0] = self.pos[i, 0] + R[0] * o[0] + R[1] * o[1] + R[2] * o[2]
            x[1] = self.pos[i, 1] + R[3] * o[0] + R[4] * o[1] + R[5] * o[2]
            x[2] = self.pos[i, 2] + R[6] * o[0] + R[7] * o[1] + R[8] * o[2]
            dx = x[0] - self.mpos_built[a, 0]
            dy = x[1] - self.mpos_built[a, 1]
            dz = x[2] - self.mpos_built[a, 2]
            dd = dx * dx + dy * dy + dz * dz
            if dd > mx:
                mx = dd
        return mx

    cdef void _member_pair(self, int k, int tid) noexcept nogil:
        """Listed member pair k (members of two different bodies); walton-braun only
        (scene.py refuses hertz for clumps)."""
        cdef int a = self.pair_i[k], b = self.pair_j[k]
        cdef Contact c
        if not sphere_sphere(self.sphere_radius, &self.mpos[a, 0], self.sphere_radius, &self.mpos[b, 0], &c):
            self._clear_pair_history(k)
            return
        if PANCOAT_GUARD_OVERLAP and c.depth > self.maxdepth_t[tid, 0]:
            self.maxdepth_t[tid, 0] = c.depth
        self.counts_t[tid, PAIR_PATCH_PATCH] += 1
        self._pair_force(k, tid, self.mbody[a], self.mbody[b], &c, 0.0, 0.0)

    cdef void _member_walls(self, int a, int tid) noexcept nogil:
        """Member a against every wall (history per member and wall)."""
        cdef int w, touching, i = self.mbody[a]
        cdef Contact c
        cdef double radial2, rm = self.sphere_radius
        cdef const double* x = &self.mpos[a, 0]
        if self.fixed[i]:
            return
        for w in range(self.nwalls):
            touching = 0
            if self._wall_reach(w, x, rm):
                touching = self._wall_kernel(w, x, &self.rot[i, 0], &c, 0)
            if not touching:
                self._clear_wall_history(a, w)
                continue
            if PANCOAT_GUARD_OVERLAP and c.depth > self.maxdepth_t[tid, 0]:
                self.maxdepth_t[tid, 0] = c.depth
            self.counts_t[tid, 3] += 1
            self._wall_force(a, w, tid, i, &c, 0.0)

    def member_positions(self):
        """World positions of all members now (N_bodies x members, 3), for tests and views."""
        if not self.clump:
            return np.zeros((0, 3))
        self._place_members()
        return np.asarray(self.mpos).copy()

    # ------------------------------------------------------------------ liquid bridges
    # Everything below runs only when liquid_on (the scene has [liquid]); the model itself
    # (bridge life, R*, Eq. 2.54/2.55/2.57, the exact dashpot) is in core/_liquid.pxd.
    def _init_liquid(self, dict d):
        self.liquid.viscosity = d["viscosity"]
        self.liquid.surface_tension = d["surface_tension"]
        self.liquid.volume = d["volume"]
        self.liquid.cos_theta = d["cos_theta"]
        self.liquid.sin_theta = d["sin_theta"]
        self.liquid.s_c = d["limiting_separation"]
        self.liquid.rupture = d["rupture_distance"]
        self.liquid.face_radius = d.get("face_radius", 0.0)
        self.liquid_walls = 1 if d.get("wet_walls", False) else 0
        self.liquid_reach = self.liquid.rupture
        self.liquid_stage_runs = 0
        nw = max(self.nwalls, 1)
        self.lq_k = np.zeros(max(self.n, 1), np.int32)
        self.lw_on = np.zeros((max(self.n, 1), nw), np.int8)
        self.lw_geo = np.zeros((max(self.n, 1), nw, 8))

    def _allocate_liquid_pairs(self, int capacity, int m):
        """Bridge state beside the pair history, keeping the first m pairs'."""
        on = np.zeros(capacity, np.int8); hint = np.zeros((capacity, 3))
        if m > 0 and self.liquid_capacity > 0:
            on[:m] = self.l_on[:m]; hint[:m] = self.l_hint[:m]
        self.l_on = on; self.l_hint = hint
        self.l_geo = np.zeros((capacity, 8))
        self.lo_on = np.zeros(capacity, np.int8); self.lo_hint = np.zeros((capacity, 3))
        self.liquid_capacity = capacity

    cdef inline void _bridge_setup(self, int tid, int ia, int ib, int wall, const Contact* g, double gap,
                                   double* geo) noexcept nogil:
        """Coefficients of a live bridge into geo (normal, point, c_n, c_t); its capillary
        force (attractive: +F n on A, -F n on B) straight into the step's forces.  ib < 0
        is a wall."""
        cdef double s_eff = limited_separation(gap, &self.liquid)
        cdef double r_star = bridge_r_star(g.radius_a, g.radius_b, s_eff, &self.liquid)
        cdef double fc
        cdef double f[3]
        viscous_coefficients(r_star, s_eff, &self.liquid, &geo[6], &geo[7])
        geo[0] = g.normal[0]; geo[1] = g.normal[1]; geo[2] = g.normal[2]
        geo[3] = g.point[0]; geo[4] = g.point[1]; geo[5] = g.point[2]
        fc = capillary_force(r_star, gap, &self.liquid)
        if fc > 0.0:
            f[0] = fc * g.normal[0]; f[1] = fc * g.normal[1]; f[2] = fc * g.normal[2]
            self._accumulate(tid, ia, f, g.point)
            if ib >= 0:
                f[0] = -f[0]; f[1] = -f[1]; f[2] = -f[2]
                self._accumulate(tid, ib, f, g.point)
            # the attraction takes energy while the surfaces part (separation speed > 0)
            self.lq_diss_t[tid, 0] += fc * self._separation_speed(ia, ib, g.normal, g.point, wall) * self.dt

    cdef inline double _separation_speed(self, int ia, int ib, const double* n, const double* p,
                                         int wall) noexcept nogil:
        """(v_B - v_A) . n at p; a wall B (ib < 0) moves with the drum when it turns."""
        cdef double va[3]
        cdef double vb[3]
        self._surface_velocity(ia, p, va)
        if ib >= 0:
            self._surface_velocity(ib, p, vb)
        elif self.wall_moves[wall]:
            vb[0] = self.omega * p[2]; vb[1] = 0.0; vb[2] = -self.omega * p[0]
        else:
            vb[0] = 0.0; vb[1] = 0.0; vb[2] = 0.0
        return (vb[0] - va[0]) * n[0] + (vb[1] - va[1]) * n[1] + (vb[2] - va[2]) * n[2]

    cdef void _pair_liquid(self, int k, int tid, int touching, Contact* c) noexcept nogil:
        """Bridge of pair k: forms on touch (c is then the dry contact), else, while alive,
        its gap and geometry come from the pair's own kernel searched up to the rupture
        gap (_pair_gap)."""
        cdef int i = self.pair_i[k], j = self.pair_j[k]
        cdef Contact g
        cdef double gap
        if touching:
            self.l_on[k] = 1
            self.l_hint[k, 0] = c.normal[0]; self.l_hint[k, 1] = c.normal[1]; self.l_hint[k, 2] = c.normal[2]
            self._bridge_setup(tid, i, j, 0, c, 0.0, &self.l_geo[k, 0])
            return
        if not self.l_on[k]:
            return
        gap = -g.depth if self._pair_gap(k, &g) else 1e300
        if not bridge_alive(1, 0, gap, &self.liquid):
            self.l_on[k] = 0
            return
        self._bridge_setup(tid, i, j, 0, &g, gap, &self.l_geo[k, 0])

    cdef void _wall_liquid(self, int i, int w, int tid, int touching, Contact* c) noexcept nogil:
        """Bridge between particle i and wall w (scene liquid.wet_walls = true); while it
        lives apart, the wall's own kernel gives its gap (apart = 1)."""
        cdef Contact g
        cdef double gap
        if touching:
            self.lw_on[i, w] = 1
            self._bridge_setup(tid, i, -1, w, c, 0.0, &self.lw_geo[i, w, 0])
            return
        if not self.lw_on[i, w]:
            return
        self._wall_kernel(w, &self.pos[i, 0], &self.rot[i, 0], &g, 1)
        gap = -g.depth
        if not bridge_alive(1, 0, gap, &self.liquid):
            self.lw_on[i, w] = 0
            return
        self._bridge_setup(tid, i, -1, w, &g, gap, &self.lw_geo[i, w, 0])

    cdef inline void _point_kinematics(self, int i, const double* p, double* v, double* acc,
                                       double* r) noexcept nogil:
        """Velocity and acceleration (by this step's forces, before the dashpots) of body
        i's material point at p; r = p - x_i.  Fixed bodies do not move."""
        cdef double o[6]
        cdef double al[3]
        cdef double im = self.inv_mass[i]
        cdef int t, m
        r[0] = p[0] - self.pos[i, 0]; r[1] = p[1] - self.pos[i, 1]; r[2] = p[2] - self.pos[i, 2]
        self._surface_velocity(i, p, v)
        if self.fixed[i]:
            acc[0] = 0.0; acc[1] = 0.0; acc[2] = 0.0
            return
        # the step's force and torque so far: thread 0's buffer plus the others' (read only
        # here; the integrator folds them as usual)
        for m in range(6):
            o[m] = self.ft[i, m]
        for t in range(self.nthreads - 1):
            for m in range(6):
                o[m] += self.ft_extra[t, i, m]
        self._inv_inertia_world(i, &o[3], al)
        acc[0] = o[0] * im + self.gravity[0] + al[1] * r[2] - al[2] * r[1]
        acc[1] = o[1] * im + self.gravity[1] + al[2] * r[0] - al[0] * r[2]
        acc[2] = o[2] * im + self.gravity[2] + al[0] * r[1] - al[1] * r[0]

    cdef inline void _inv_inertia_world(self, int i, const double* x, double* out) noexcept nogil:
        """out = I^-1 x in the world frame: R diag(1/I) R^T x (tablets), x / I (spheres)."""
        cdef double* R
        cdef double bx, by, bz
        if self.isotropic:
            out[0] = x[0] * self.inv_inertia[i, 0]; out[1] = x[1] * self.inv_inertia[i, 0]
            out[2] = x[2] * self.inv_inertia[i, 0]
            return
        R = &self.rot[i, 0]
        bx = (R[0] * x[0] + R[3] * x[1] + R[6] * x[2]) * self.inv_inertia[i, 0]
        by = (R[1] * x[0] + R[4] * x[1] + R[7] * x[2]) * self.inv_inertia[i, 1]
        bz = (R[2] * x[0] + R[5] * x[1] + R[8] * x[2]) * self.inv_inertia[i, 2]
        out[0] = R[0] * bx + R[1] * by + R[2] * bz
        out[1] = R[3] * bx + R[4] * by + R[5] * bz
        out[2] = R[6] * bx + R[7] * by + R[8] * bz

    cdef inline void _response(self, int i, const double* r, const double* d, double share,
                               double* out) noexcept nogil:
        """out += share * (change of body i's point velocity at r per unit impulse along d):
        d/m + (I^-1 (r x d)) x r.  share = the bridges on i (the mass split)."""
        cdef double rd[3]
        cdef double al[3]
        if self.fixed[i]:
            return
        rd[0] = r[1] * d[2] - r[2] * d[1]; rd[1] = r[2] * d[0] - r[0] * d[2]; rd[2] = r[0] * d[1] - r[1] * d[0]
        self._inv_inertia_world(i, rd, al)
        out[0] += share * (d[0] * self.inv_mass[i] + al[1] * r[2] - al[2] * r[1])
        out[1] += share * (d[1] * self.inv_mass[i] + al[2] * r[0] - al[0] * r[2])
        out[2] += share * (d[2] * self.inv_mass[i] + al[0] * r[1] - al[1] * r[0])

    cdef void _dashpot(self, int tid, int ia, int ib, int wall, const double* geo) noexcept nogil:
        """Viscous normal (Eq. 2.55) and tangential (Eq. 2.57) dashpots of one bridge, each
        integrated exactly over the step (dashpot_impulse) for the relative motion of the
        two surface points.  The inverse effective mass w includes both bodies' rotation
        at the contact point.  Bridges are solved side by side (each sees the forces of
        steps 2-3, not the other bridges' dashpots); a body with k bridges lends each of
        them 1/k of its mass and inertia, so that the new velocity of each body is the mean
        of k dissipative two-body updates: with any number of stiff bridges a step can
        only take kinetic energy (convexity), never overshoot.  The normal dashpot is
        applied first and the tangential one sees its result."""
        cdef double va[3]
        cdef double vb[3]
        cdef double aa[3]
        cdef double ab[3]
        cdef double ra[3]
        cdef double rb[3]
        cdef double vrel[3]
        cdef double arel[3]
        cdef double resp[3]
        cdef double t[3]
        cdef double f[3]
        cdef double n0 = geo[0], n1 = geo[1], n2 = geo[2], c_n = geo[6], c_t = geo[7]
        cdef double ka = <double>self.lq_k[ia], kb = 0.0, u, an, wn, jn, jt, u_end, s, at, wt
        cdef double dt = self.dt, nrm
        cdef const double* p = &geo[3]
        cdef int m
        self._point_kinematics(ia, p, va, aa, ra)
        if ib >= 0:
            kb = <double>self.lq_k[ib]
            self._point_kinematics(ib, p, vb, ab, rb)
        else:
            if self.wall_moves[wall]:
                vb[0] = self.omega * p[2]; vb[1] = 0.0; vb[2] = -self.omega * p[0]
            else:
                vb[0] = 0.0; vb[1] = 0.0; vb[2] = 0.0
            ab[0] = 0.0; ab[1] = 0.0; ab[2] = 0.0     # a wall turning steadily: no tangential acceleration
            # (rb is read only for a second body; set for GCC, which after inlining
            # _response cannot see that its reads and this branch exclude each other)
            rb[0] = 0.0; rb[1] = 0.0; rb[2] = 0.0
        for m in range(3):
            vrel[m] = vb[m] - va[m]; arel[m] = ab[m] - aa[m]
        # normal
        u = vrel[0] * n0 + vrel[1] * n1 + vrel[2] * n2
        an = arel[0] * n0 + arel[1] * n1 + arel[2] * n2
        resp[0] = 0.0; resp[1] = 0.0; resp[2] = 0.0
        self._response(ia, ra, geo, ka, resp)
        if ib >= 0:
            self._response(ib, rb, geo, kb, resp)
        wn = resp[0] * n0 + resp[1] * n1 + resp[2] * n2
        jn = 0.0
        if c_n > 0.0 and wn > 0.0:
            jn = dashpot_impulse(u, an, c_n, wn, dt, &u_end)
            self.lq_diss_t[tid, 0] += jn * 0.5 * (u + u_end)
            for m in range(3):
                vrel[m] -= jn * resp[m]
        # tangential, along the relative slip (or, at rest, the way the forces push it)
        jt = 0.0
        if c_t > 0.0:
            u = vrel[0] * n0 + vrel[1] * n1 + vrel[2] * n2
            t[0] = vrel[0] - u * n0; t[1] = vrel[1] - u * n1; t[2] = vrel[2] - u * n2
            s = sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2])
            if s == 0.0:
                an = arel[0] * n0 + arel[1] * n1 + arel[2] * n2
                t[0] = arel[0] - an * n0; t[1] = arel[1] - an * n1; t[2] = arel[2] - an * n2
                s = sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2])
                nrm = 0.0
            else:
                nrm = s
            if s > 0.0:
                t[0] /= s; t[1] /= s; t[2] /= s
                at = arel[0] * t[0] + arel[1] * t[1] + arel[2] * t[2]
                resp[0] = 0.0; resp[1] = 0.0; resp[2] = 0.0
                self._response(ia, ra, t, ka, resp)
                if ib >= 0:
                    self._response(ib, rb, t, kb, resp)
                wt = resp[0] * t[0] + resp[1] * t[1] + resp[2] * t[2]
                if wt > 0.0:
                    jt = dashpot_impulse(nrm, at, c_t, wt, dt, &u_end)
                    self.lq_diss_t[tid, 0] += jt * 0.5 * (nrm + u_end)
        else:
            # no tangential dashpot: jt = 0, but f below takes jt * t, and 0 times an
            # unset t could be NaN
            t[0] = 0.0; t[1] = 0.0; t[2] = 0.0
        if jn == 0.0 and jt == 0.0:
            return
        # impulse J along n and t on A (toward B's motion), -J on B, as forces over dt
        f[0] = (jn * n0 + jt * t[0]) / dt
        f[1] = (jn * n1 + jt * t[1]) / dt
        f[2] = (jn * n2 + jt * t[2]) / dt
        self._accumulate_liquid(tid, ia, f, ra)
        if ib >= 0:
            f[0] = -f[0]; f[1] = -f[1]; f[2] = -f[2]
            self._accumulate_liquid(tid, ib, f, rb)

    cdef inline void _accumulate_liquid(self, int tid, int i, const double* f, const double* r) noexcept nogil:
        cdef double* o = &self.lq_ft[tid, i, 0]
        o[0] += f[0]; o[1] += f[1]; o[2] += f[2]
        o[3] += r[1] * f[2] - r[2] * f[1]
        o[4] += r[2] * f[0] - r[0] * f[2]
        o[5] += r[0] * f[1] - r[1] * f[0]

    cdef void _liquid_dashpots(self) noexcept nogil:
        """Stage 3b: every live bridge's dashpots against the step's other forces."""
        cdef int n = self.n, nth = self.nthreads, i, k, t, w, m, live = 0, kp, ip
        cdef int npairs = self.npairs, nitems = self.npairs + (self.n if self.liquid_walls else 0)
        for i in range(n):
            self.lq_k[i] = 0
        for k in range(self.npairs):
            if self.l_on[k] and (self.l_geo[k, 6] > 0.0 or self.l_geo[k, 7] > 0.0):
                self.lq_k[self.pair_i[k]] += 1
                self.lq_k[self.pair_j[k]] += 1
                live += 1
        if self.liquid_walls:
            for i in range(n):
                for w in range(self.nwalls):
                    if self.lw_on[i, w] and (self.lw_geo[i, w, 6] > 0.0 or self.lw_geo[i, w, 7] > 0.0):
                        self.lq_k[i] += 1
                        live += 1
        self.liquid_stage_runs += 1
        if live == 0:
            return
        # one parallel region for pair and wall bridges (items >= npairs are particles)
        for kp in prange(nitems, num_threads=nth, schedule="static"):
            if kp < npairs:
                if self.l_on[kp] and (self.l_geo[kp, 6] > 0.0 or self.l_geo[kp, 7] > 0.0):
                    self._dashpot(threadid(), self.pair_i[kp], self.pair_j[kp], 0, &self.l_geo[kp, 0])
            else:
                for w in range(self.nwalls):
                    if self.lw_on[kp - npairs, w] and (self.lw_geo[kp - npairs, w, 6] > 0.0
                                                      or self.lw_geo[kp - npairs, w, 7] > 0.0):
                        self._dashpot(threadid(), kp - npairs, -1, w, &self.lw_geo[kp - npairs, w, 0])
        for ip in prange(n, num_threads=nth, schedule="static"):
            for t in range(nth):
                for m in range(6):
                    self.ft[ip, m] += self.lq_ft[t, ip, m]
                    self.lq_ft[t, ip, m] = 0.0

    def bridge_count(self):
        """Live bridges now: (particle-particle, particle-wall)."""
        if not self.liquid_on:
            return 0, 0
        pp = int(np.count_nonzero(np.asarray(self.l_on[:self.npairs])))
        pw = int(np.count_nonzero(np.asarray(self.lw_on))) if self.liquid_walls else 0
        return pp, pw

    @property
    def bridge_dissipation(self):
        """Energy taken by the bridges so far [J]: viscous (J (u + u_end)/2 per dashpot
        and step) plus the capillary force's work while surfaces part."""
        return float(np.sum(np.asarray(self.lq_diss_t)[:, 0])) if self.liquid_on else 0.0


    # ------------------------------------------------------------------ integration
    cdef void _integrate(self, int i, int tid) noexcept nogil:
        cdef double dt = self.dt, ax, ay, az, tbx, tby, tbz, wx, wy, wz, dwx, dwy, dwz
        cdef double Ix, Iy, Iz, gx, gy, gz, v2
        cdef double* wb
        cdef double* dw
        cdef double* ow
        cdef const double* Ib
        cdef const double* iI
        cdef double* R = &self.rot[i, 0]
        cdef double* o = &self.ft[i, 0]
        cdef int t
        for t in range(self.nthreads - 1):
            o[0] += self.ft_extra[t, i, 0]; o[1] += self.ft_extra[t, i, 1]; o[2] += self.ft_extra[t, i, 2]
            o[3] += self.ft_extra[t, i, 3]; o[4] += self.ft_extra[t, i, 4]; o[5] += self.ft_extra[t, i, 5]
            self.ft_extra[t, i, 0] = 0.0; self.ft_extra[t, i, 1] = 0.0; self.ft_extra[t, i, 2] = 0.0
            self.ft_extra[t, i, 3] = 0.0; self.ft_extra[t, i, 4] = 0.0; self.ft_extra[t, i, 5] = 0.0
        if self.fixed[i]:
            return
        if self.isotropic:
            self._integrate_sphere(i, tid, o)
            return
        v2 = self._leapfrog(i, o)
        # torque into the body frame: tau_b = R^T tau
        tbx = R[0] * o[3] + R[3] * o[4] + R[6] * o[5]
        tby = R[1] * o[3] + R[4] * o[4] + R[7] * o[5]
        tbz = R[2] * o[3] + R[5] * o[4] + R[8] * o[5]
        # (row pointers, as in _accumulate: indexed memoryview access reloads base and
        # stride after every store)
        wb = &self.omb[i, 0]
        dw = &self.domega[i, 0]
        Ib = &self.inertia[i, 0]
        iI = &self.inv_inertia[i, 0]
        Ix = Ib[0]; Iy = Ib[1]; Iz = Ib[2]
        # per-step constants of Eq. 2.9-2.11: tau/I and (I_j - I_k)/I_i, times dt
        ax = iI[0] * dt; ay = iI[1] * dt; az = iI[2] * dt
        tbx *= ax; tby *= ay; tbz *= az
        gx = (Iy - Iz) * ax; gy = (Iz - Ix) * ay; gz = (Ix - Iy) * az
        # Eq. 2.8: extrapolate with the last increment; Eq. 2.9-2.11: predict
        wx = wb[0] + 0.5 * dw[0]
        wy = wb[1] + 0.5 * dw[1]
        wz = wb[2] + 0.5 * dw[2]
        dwx = tbx + gx * wy * wz
        dwy = tby + gy * wz * wx
        dwz = tbz + gz * wx * wy
        # Eq. 2.12: correct the mid-step estimate; Eq. 2.13-2.15: corrected increments
        wx = wb[0] + 0.5 * dwx
        wy = wb[1] + 0.5 * dwy
        wz = wb[2] + 0.5 * dwz
        dwx = tbx + gx * wy * wz
        dwy = tby + gy * wz * wx
        dwz = tbz + gz * wx * wy
        # Eq. 2.16
        wx = wb[0] + dwx; wy = wb[1] + dwy; wz = wb[2] + dwz
        wb[0] = wx; wb[1] = wy; wb[2] = wz
        dw[0] = dwx; dw[1] = dwy; dw[2] = dwz
        # Eq. 2.50-2.52, the body-frame increment on the right
        if wx != 0.0 or wy != 0.0 or wz != 0.0:
            turn_quaternion(&self.quat[i, 0], wx, wy, wz, dt, True, (self.step & (RENORM_EVERY - 1)) == 0)
            quat_to_rot(&self.quat[i, 0], R)
        ow = &self.omw[i, 0]
        ow[0] = R[0] * wx + R[1] * wy + R[2] * wz
        ow[1] = R[3] * wx + R[4] * wy + R[5] * wz
        ow[2] = R[6] * wx + R[7] * wy + R[8] * wz
        self._after_move(i, tid, v2, wx * wx + wy * wy + wz * wz)

    cdef void _integrate_sphere(self, int i, int tid, double* o) noexcept nogil:
        """Spheres: isotropic inertia makes Euler's equations (2.5-2.7) free of gyroscopic
        terms in any frame, so omega is stepped in the world frame (leapfrog, like Eq.
        2.3) and the orientation, kept only for output, turns by the world-frame
        increment on the left.  No rotation matrix is needed."""
        cdef double dt = self.dt, ii = self.inv_inertia[i, 0] * dt
        cdef double wx, wy, wz
        cdef double* w = &self.omw[i, 0]
        cdef double* wb = &self.omb[i, 0]
        cdef double v2 = self._leapfrog(i, o)
        wx = w[0] + o[3] * ii
        wy = w[1] + o[4] * ii
        wz = w[2] + o[5] * ii
        w[0] = wx; w[1] = wy; w[2] = wz
        wb[0] = wx; wb[1] = wy; wb[2] = wz   # any frame will do
        # the orientation only feeds the output: the world-frame increment on the left
        turn_quaternion(&self.quat[i, 0], wx, wy, wz, dt, False, (self.step & (RENORM_EVERY - 1)) == 0)
        self._after_move(i, tid, v2, wx * wx + wy * wy + wz * wz)

    cdef inline double _leapfrog(self, int i, const double* o) noexcept nogil:
        """Eq. 2.3-2.4: v(n+1/2) = v(n-1/2) + (g + F/m) dt, x(n+1) = x(n) + v(n+1/2) dt.
        Returns |v(n+1/2)|^2 for the guard's speed bound from registers (reloading vel[i]
        afterwards costs: any double* store may alias it)."""
        cdef double dt = self.dt, im = self.inv_mass[i], vx, vy, vz
        cdef double* v = &self.vel[i, 0]
        cdef double* x = &self.pos[i, 0]
        vx = v[0] + (self.gravity[0] + o[0] * im) * dt
        vy = v[1] + (self.gravity[1] + o[1] * im) * dt
        vz = v[2] + (self.gravity[2] + o[2] * im) * dt
        v[0] = vx; v[1] = vy; v[2] = vz
        x[0] += vx * dt
        x[1] += vy * dt
        x[2] += vz * dt
        return vx * vx + vy * vy + vz * vz

    cdef inline void _after_move(self, int i, int tid, double v2, double w2) noexcept nogil:
        """The guard's speed check and the neighbour list's displacement check, folded into
        the integration so they cost a few compares.  NaN fails every comparison, so
        "not (v2 <= limit)" catches a non-finite velocity too.  v2 = |v|^2 from _leapfrog.
        A spin alone is not bounded here (it cost 0.6 % of a sphere step): a runaway spin
        drives the contact forces and so the speeds, and a non-finite one is caught by
        Simulation's energy check after every chunk, before any frame is written.
        The largest |v|^2 and |omega|^2 feed the motion budget of the pairs kept apart."""
        cdef double dx, dy, dz, dd
        if PANCOAT_GUARD_SPEED and not (v2 <= self.speed_limit2):
            if self.bad_t[tid, 0] < 0:
                self.bad_t[tid, 0] = i
        dx = self.pos[i, 0] - self.pos_built[i, 0]
        dy = self.pos[i, 1] - self.pos_built[i, 1]
        dz = self.pos[i, 2] - self.pos_built[i, 2]
        dd = dx * dx + dy * dy + dz * dz
        if dd > self.maxdisp_t[tid, 0]:
            self.maxdisp_t[tid, 0] = dd
        if v2 > self.vmax2_t[tid, 0]:
            self.vmax2_t[tid, 0] = v2
        if w2 > self.wmax2_t[tid, 0]:
            self.wmax2_t[tid, 0] = w2

    cdef void _omega_world_all(self):
        cdef int i
        cdef double* R
        for i in range(self.n):
            R = &self.rot[i, 0]
            self.omw[i, 0] = R[0] * self.omb[i, 0] + R[1] * self.omb[i, 1] + R[2] * self.omb[i, 2]
            self.omw[i, 1] = R[3] * self.omb[i, 0] + R[4] * self.omb[i, 1] + R[5] * self.omb[i, 2]
            self.omw[i, 2] = R[6] * self.omb[i, 0] + R[7] * self.omb[i, 1] + R[8] * self.omb[i, 2]

    # ------------------------------------------------------------------ the loop
    cdef inline void _zero_ft(self) noexcept nogil:
        cdef int i
        for i in range(self.n):
            self.ft[i, 0] = 0.0; self.ft[i, 1] = 0.0; self.ft[i, 2] = 0.0
            self.ft[i, 3] = 0.0; self.ft[i, 4] = 0.0; self.ft[i, 5] = 0.0

    cdef void _dry_contacts(self) noexcept nogil:
        """The contacts of a dry step in one parallel region, with no barrier inside: each
        thread takes a contiguous share of the listed pairs, lists those whose wait is
        over (branch-free: a walk that skipped would mispredict on every other pair),
        evaluates them, then takes its share of the bodies' walls.  Only thread 0 writes
        ft (the others have ft_extra), so it zeroes ft first itself."""
        cdef int nth = self.nthreads, n = self.n, npairs = self.npairs
        # (set here although each thread sets its own: Cython passes the variables of a
        # parallel block in as firstprivate, and GCC warns of copying uninitialised ones)
        cdef int tid = 0, team = 1, lo = 0, hi = 0, mm = 0, kp = 0, ip = 0, k = 0, nt = 0
        cdef double budget = self.motion
        with parallel(num_threads=nth):
            tid = threadid()
            team = pancoat_team_size()      # OpenMP may grant fewer threads than asked
            if tid == 0:
                self._zero_ft()
            if team == nth:
                lo = self.pair_split[tid]
                hi = self.pair_split[tid + 1]
            else:
                lo = <int>((<long long>npairs * tid) // team)
                hi = <int>((<long long>npairs * (tid + 1)) // team)
            mm = lo
            for kp in range(lo, hi):
                self.active[mm] = kp
                mm = mm + (self.h_skip[kp] <= budget)
            self.evals_t[tid, 0] = mm - lo
            if self.pair_cached:
                # the narrow phase of all, then the forces of those touching: two loops
                # of like work, each its own branches, not one that alternates
                nt = lo
                for kp in range(lo, mm):
                    k = self.active[kp]
                    self.touched[nt] = k
                    if self._tablet_pair_contact(k, &self.cbuf[nt]):
                        nt = nt + 1
                    else:
                        self._pair_apart(k, &self.cbuf[nt])
                for kp in range(lo, nt):
                    self._pair_response(self.touched[kp], tid, 1, &self.cbuf[kp])
            else:
                for kp in range(lo, mm):
                    self._pair_sphere(self.active[kp], tid)
            lo = <int>((<long long>n * tid) // team)
            hi = <int>((<long long>n * (tid + 1)) // team)
            for ip in range(lo, hi):
                self._walls(ip, tid)
        for tid in range(nth):
            self.pair_evals += self.evals_t[tid, 0]
            self.evals_t[tid, 0] = 0

    cdef inline void _reset_tallies(self) noexcept nogil:
        """The step's per-thread tallies, before its contacts."""
        cdef int t, k
        for t in range(self.nthreads):
            for k in range(NCOUNT):
                self.counts_t[t, k] = 0
            self.maxdepth_t[t, 0] = 0.0
            self.maxdisp_t[t, 0] = 0.0
            self.vmax2_t[t, 0] = 0.0
            self.wmax2_t[t, 0] = 0.0

    cdef void _wet_contacts(self) noexcept nogil:
        """Contacts with liquid bridges: every listed pair and every wall, each contact's
        bridge beside its dry force (the bridges outlive the touch, so nothing waits)."""
        cdef int kp, ip, nth = self.nthreads
        self._zero_ft()
        for kp in prange(self.npairs, num_threads=nth, schedule="static"):
            self._pair_wet(kp, threadid())
        for ip in prange(self.n, num_threads=nth, schedule="static"):
            self._walls_wet(ip, threadid())

    cdef void _member_contacts(self) noexcept nogil:
        """Clumps: member pairs of different bodies, then every member against the walls."""
        cdef int kp, ip, nth = self.nthreads
        self._zero_ft()
        for kp in prange(self.npairs, num_threads=nth, schedule="static"):
            self._member_pair(kp, threadid())
        for ip in prange(self.nmembers, num_threads=nth, schedule="static"):
            self._member_walls(ip, threadid())

    cdef int _overlap_guard(self) noexcept nogil:
        cdef int t
        cdef double md = 0.0
        for t in range(self.nthreads):
            if self.maxdepth_t[t, 0] > md:
                md = self.maxdepth_t[t, 0]
        if not (md <= self.depth_limit):
            self.fail_status = STATUS_OVERLAP
            self.fail_value = md
            return STATUS_OVERLAP
        return STATUS_OK

    cdef void _integrate_all(self) noexcept nogil:
        cdef int ip
        for ip in prange(self.n, num_threads=self.nthreads, schedule="static"):
            self._integrate(ip, threadid())

    cdef int _end_of_step(self) noexcept nogil:
        """The motion budget, the step count and the drum's turn; then the guard's verdict
        on this step's speeds and the neighbour list's displacement check."""
        cdef int t, k, bad = -1, nth = self.nthreads
        cdef double vm = 0.0, wm = 0.0, mx = 0.0
        # the budget: in this step's move no pair closed by more than the two bodies'
        # largest displacement and, for a turn, turn times its lever (chord <= arc); the
        # 1e-6 and 1e-14 m cover rounding
        for t in range(nth):
            if self.vmax2_t[t, 0] > vm:
                vm = self.vmax2_t[t, 0]
            if self.wmax2_t[t, 0] > wm:
                wm = self.wmax2_t[t, 0]
        self.motion += (2.0 * (1.0 + 1e-6) * self.dt) * (sqrt(vm) + self.rot_reach * sqrt(wm)) + 1e-14
        self.step += 1
        self.drum_angle += self.omega * self.dt
        for t in range(nth):
            if self.bad_t[t, 0] >= 0 and bad < 0:
                bad = self.bad_t[t, 0]
            if self.maxdisp_t[t, 0] > mx:
                mx = self.maxdisp_t[t, 0]
        if bad >= 0:
            self.fail_particle = bad
            self.fail_status = STATUS_NONFINITE
            for k in range(3):
                if not (self.pos[bad, k] == self.pos[bad, k]) or not (self.vel[bad, k] == self.vel[bad, k]):
                    return STATUS_NONFINITE
            self.fail_status = STATUS_SPEED
            return STATUS_SPEED
        # (clumps test their members' displacement in place_members)
        if mx > 0.25 * self.skin * self.skin and not self.clump:
            self.need_rebuild = 1
        return STATUS_OK

    cdef inline int _run_stage(self, int stage) noexcept nogil:
        """One stage of the step (the one switch over the stage list)."""
        cdef int st
        if stage == STAGE_NEIGHBOURS:
            if self.need_rebuild:
                st = self._rebuild()
                if st != STATUS_OK:
                    return st
                self.need_rebuild = 0
        elif stage == STAGE_CONTACTS_DRY:
            self._reset_tallies()
            self._dry_contacts()     # zeroes ft itself, in the parallel region
        elif stage == STAGE_INTEGRATE:
            self._integrate_all()
        elif stage == STAGE_END_OF_STEP:
            return self._end_of_step()
        elif stage == STAGE_OVERLAP_GUARD:
            if PANCOAT_GUARD_OVERLAP:
                return self._overlap_guard()
        elif stage == STAGE_CONTACTS_WET:
            if PANCOAT_LIQUID:
                self._reset_tallies()
                self._wet_contacts()
        elif stage == STAGE_LIQUID_DASHPOTS:
            if PANCOAT_LIQUID:
                self._liquid_dashpots()
        elif stage == STAGE_PLACE_MEMBERS:
            # members follow their bodies' new poses; the list is per member, so its
            # displacement test is too (a turn moves members with the body still)
            if self._place_members() > 0.25 * self.skin * self.skin:
                self.need_rebuild = 1
        elif stage == STAGE_CONTACTS_MEMBERS:
            self._reset_tallies()
            self._member_contacts()
        return STATUS_OK

    cdef int _advance(self, long long nsteps, long long* done) noexcept nogil:
        """nsteps steps of the stage list; stops at the first stage that fails (a step
        that reached end_of_step counts as done, as its state is complete)."""
        cdef long long s
        cdef int q, st
        done[0] = 0
        for s in range(nsteps):
            for q in range(self.nstages):
                st = self._run_stage(self.stage[q])
                if st != STATUS_OK:
                    if self.stage[q] == STAGE_END_OF_STEP:
                        done[0] += 1
                    return st
            done[0] += 1
        return STATUS_OK

    def advance(self, long long nsteps):
        """Run nsteps with the GIL released; returns (status, steps_done)."""
        cdef long long done = 0, total = 0
        cdef int st, k
        # the state may have been changed between calls: every pair is evaluated again
        self.motion = 0.0
        for k in range(self.npairs):
            self.h_skip[k] = 0.0
        while True:
            with nogil:
                st = self._advance(nsteps - total, &done)
            total += done
            if st == STATUS_GROW:
                self._allocate_pairs(2 * self.capacity)
                continue
            return st, total

    # ------------------------------------------------------------------ read-outs
    def counts(self):
        """Active contacts of the last step per COUNT_COLUMNS entry."""
        return np.asarray(self.counts_t)[:, :NCOUNT].sum(axis=0)

    def max_depth(self):
        return float(np.max(np.asarray(self.maxdepth_t)[:, 0]))

    def energy(self):
        """(kinetic, potential) [J]: translational + rotational, and -m g.x, both at the
        velocities' time level.  Leapfrog keeps v at half steps (Eq. 2.3-2.4): after a
        step the state holds x(n+1) and v(n+1/2), so the potential is taken at
        x(n+1/2) = x(n+1) - v(n+1/2) dt/2.  Taken at x(n+1) instead, it is half a step
        ahead of the kinetic energy, and the sum drifts by m g^2 dt^2 / 2 a step in free
        flight and jumps by m g |v_z| dt at each bounce: over 100 bounces that was a
        spurious 1-2 % (leapfrog itself is exact for a constant force)."""
        cdef int i
        cdef double ke = 0.0, pe = 0.0, h = 0.5 * self.dt
        for i in range(self.n):
            if self.fixed[i]:
                continue
            ke += 0.5 * self.mass[i] * (self.vel[i, 0] ** 2 + self.vel[i, 1] ** 2 + self.vel[i, 2] ** 2)
            ke += 0.5 * (self.inertia[i, 0] * self.omb[i, 0] ** 2 + self.inertia[i, 1] * self.omb[i, 1] ** 2
                         + self.inertia[i, 2] * self.omb[i, 2] ** 2)
            pe -= self.mass[i] * (self.gravity[0] * (self.pos[i, 0] - h * self.vel[i, 0])
                                  + self.gravity[1] * (self.pos[i, 1] - h * self.vel[i, 1])
                                  + self.gravity[2] * (self.pos[i, 2] - h * self.vel[i, 2]))
        return ke, pe

    def narrow_phase_stats(self):
        """How the last step answered each listed tablet pair: counts of (touching,
        separated) pairs by TT_BY_SEARCH, TT_BY_BOUND, TT_BY_RENEWED_BOUND (for bench and
        profiling; pairs beyond the bounding spheres are not counted)."""
        out = np.zeros((2, 3), np.int64)
        cdef int k
        if not self.pair_cached:
            return out
        for k in range(self.npairs):
            if (self.pos[self.pair_j[k], 0] - self.pos[self.pair_i[k], 0]) ** 2 + \
               (self.pos[self.pair_j[k], 1] - self.pos[self.pair_i[k], 1]) ** 2 + \
               (self.pos[self.pair_j[k], 2] - self.pos[self.pair_i[k], 2]) ** 2 >= 4.0 * self.bound_radius ** 2:
                continue
            out[0 if self.h_dmax[k] != 0.0 else 1, <int>self.h_cert[k, 11]] += 1
        return out

    def pair_count(self):
        return self.npairs

    def neighbour_pairs(self):
        """Rebuild the neighbour list now and return it as (i, j) arrays, i < j (for tests
        against the brute-force O(N^2) oracle)."""
        cdef int st
        if self.clump:
            self._place_members()
        while True:
            with nogil:
                st = self._rebuild()
            if st == STATUS_GROW:
                self._allocate_pairs(2 * self.capacity)
                continue
            break
        self.need_rebuild = 0
        return (np.asarray(self.pair_i[:self.npairs]).copy(), np.asarray(self.pair_j[:self.npairs]).copy())

    @property
    def cutoff(self):
        """Centre distance below which a pair is listed [m]: 2 bounding radii + skin, plus
        the rupture gap when the scene has [liquid] (a bridge outlives the touch)."""
        return 2.0 * self.bp_radius + self.skin + self.liquid_reach
