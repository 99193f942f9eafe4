"""The contact table: which narrow-phase kernel handles each shape pair.

A scene names one particle shape (``particles.shape``) and its walls (a ``[floor]``
plane; a ``[drum]``: its cylinder and two end-wall planes).  :func:`resolve` looks up,
once, when the scene is loaded, the kernel of the particle-particle pair and of every
particle-wall pair, and refuses a pair with no kernel then, never mid-run.  The engine
(core/_engine.pyx) receives the kernels by name and switches on them once per contact.

Every kernel fills the same ``Contact`` struct (core/contact/_types.pxd): normal from A
into B, depth (> 0 overlapping), point, the features and their radii of curvature.
``gap`` says whether the kernel also gives the geometry when the surfaces are apart
(depth = -gap), which the liquid bridges need after the touch.

Adding a shape: its kernels in a file of their own under core/contact/, a row per pair
here, its class in core/shapes.py (docs/architecture.md).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Kernel:
    """One row's kernel."""

    name: str          # the engine's name for it (core/_engine.pyx KERNELS); "" = probe only
    source: str        # the file that holds it, under core/contact/
    what: str          # one line for --explain
    gap: bool = True   # fills the contact when apart too (liquid bridges can use it)
    on: str = "bodies" # "members": the kernel runs on a clump's member spheres


#: particle-particle rows, keyed by the two shapes' names (sorted)
PARTICLE_PAIRS = {
    ("sphere", "sphere"): Kernel("sphere_sphere", "_sphere.pxd", "two spheres: centre distance"),
    ("tablet", "tablet"): Kernel(
        "tablet_tablet", "_tablet.pxd",
        "exact bi-convex tablets: 3 sphere patches and 2 rims each, with a certificate per pair"),
    ("capsule", "capsule"): Kernel(
        "capsule_capsule", "_capsule.pxd",
        "two capsules: closest points of their axis segments (line contact at the overlap's middle)"),
    # mixed beds are not yet a scene option: these rows' kernels are checked through
    # core/contact/_probe.pyx by the capsule kernel tests, not run by the engine
    ("capsule", "sphere"): Kernel("", "_capsule.pxd", "capsule axis segment to the sphere centre"),
    ("capsule", "tablet"): Kernel("", "_capsule.pxd", "capsule axis segment to the tablet's nearest piece"),
    ("multisphere", "multisphere"): Kernel(
        "sphere_sphere", "_sphere.pxd",
        "member spheres of two clumps (members of one body never listed; history per member pair)",
        gap=False, on="members"),
}

#: particle-wall rows, keyed by (shape, wall kind)
WALL_PAIRS = {
    ("sphere", "plane"): Kernel("sphere_plane", "_sphere.pxd", "sphere on a plane"),
    ("sphere", "drum"): Kernel("sphere_drum", "_sphere.pxd", "sphere inside the drum cylinder"),
    ("tablet", "plane"): Kernel("tablet_plane", "_tablet.pxd", "support point of the tablet along the plane normal"),
    ("tablet", "drum"): Kernel("tablet_drum", "_tablet.pxd", "farthest tablet point from the drum axis"),
    ("capsule", "plane"): Kernel("capsule_plane", "_capsule.pxd",
                                 "capsule ends against a plane (line contact: depth-weighted point)"),
    ("capsule", "drum"): Kernel("capsule_drum", "_capsule.pxd",
                                "capsule ends against the drum cylinder (line contact: depth-weighted point)"),
    ("multisphere", "plane"): Kernel("sphere_plane", "_sphere.pxd", "member spheres on a plane",
                                     gap=False, on="members"),
    ("multisphere", "drum"): Kernel("sphere_drum", "_sphere.pxd", "member spheres inside the drum cylinder",
                                    gap=False, on="members"),
}


#: particle-mesh rows, keyed by shape: one kernel per triangle in reach; the engine keeps
#: one contact per touching face, edge or corner (core/mesh.py's feature rule)
MESH_PAIRS = {
    "sphere": Kernel("sphere_triangle", "_triangle.pxd",
                     "sphere on mesh triangles: closest point on the face, edge or corner"),
    "tablet": Kernel("tablet_triangle", "_triangle.pxd",
                     "exact tablet on mesh triangles: support point on the face, deepest point of an "
                     "edge or corner", gap=False),
}

#: the kernel files, and what --explain calls a scene that uses none of them
KERNEL_FILES = {"_sphere.pxd": "sphere geometry", "_tablet.pxd": "tablet geometry",
                "_capsule.pxd": "capsule geometry", "_triangle.pxd": "mesh-wall geometry"}


class ContactTableError(ValueError):
    """A shape pair of the scene has no kernel.  ``key`` is the scene key to change."""

    def __init__(self, key: str, message: str):
        super().__init__(message)
        self.key = key


@dataclass(frozen=True)
class Wall:
    """One wall of the scene as the engine sees it."""

    label: str         # "floor", "drum", "end wall -y", "end wall +y"
    kind: str          # "plane" or "drum"
    point: tuple
    normal: tuple
    turns: bool        # moves with the drum


@dataclass(frozen=True)
class ContactTable:
    """A scene's resolved rows: the particle-particle kernel and one per wall."""

    shape: str
    pair: Kernel
    walls: tuple       # ((Wall, Kernel), ...)
    mesh: Kernel | None = None    # the particle-triangle kernel, when the scene has mesh walls

    def lines(self) -> list[str]:
        """The rows, one per line, for --explain."""
        out = [f"{self.shape}-{self.shape:<12} {self.pair.name:<14} {self.pair.what}"]
        for wall, k in self.walls:
            out.append(f"{self.shape}-{wall.label:<12} {k.name:<14} {k.what}")
        if self.mesh is not None:
            out.append(f"{self.shape}-{'mesh':<12} {self.mesh.name:<14} {self.mesh.what}")
        return out


def scene_walls(floor, drum) -> tuple:
    """The walls of a scene's ``[floor]`` and ``[drum]`` (either None), in the engine's
    order: the floor, then the drum's cylinder and its end walls at y = -+width/2
    (normals into the drum; they turn with it), unless ``drum.walls = "mesh"``."""
    walls = []
    if floor is not None:
        walls.append(Wall("floor", "plane", tuple(floor.point), tuple(floor.normal), False))
    if drum is not None and drum.walls == "analytic":
        walls.append(Wall("drum", "drum", (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), True))
        walls.append(Wall("end wall -y", "plane", (0.0, -drum.width / 2, 0.0), (0.0, 1.0, 0.0), True))
        walls.append(Wall("end wall +y", "plane", (0.0, drum.width / 2, 0.0), (0.0, -1.0, 0.0), True))
    return tuple(walls)


def resolve(shape: str, walls: tuple, *, liquid: bool = False, wet_walls: bool = False,
            meshes: bool = False) -> ContactTable:
    """The rows for a scene of ``shape`` particles and these walls (and mesh walls when
    ``meshes``); raise ContactTableError naming the scene key when a pair has no kernel,
    or when liquid bridges need a kernel's gap that it does not give."""
    pair = PARTICLE_PAIRS.get((shape, shape))
    if pair is None or not pair.name:
        raise ContactTableError("particles.shape", f'particles.shape = "{shape}": no particle-particle '
                                f'kernel for {shape}-{shape} in the contact table')
    if liquid and not pair.gap:
        raise ContactTableError("liquid", f'no liquid bridges for particles.shape = "{shape}": its '
                                f'{shape}-{shape} kernel ({pair.name} on {pair.on}) gives no gap once '
                                f'the surfaces part, which a bridge needs')
    rows = []
    for wall in walls:
        k = WALL_PAIRS.get((shape, wall.kind))
        if k is None or not k.name:
            raise ContactTableError("particles.shape", f'particles.shape = "{shape}": no kernel for '
                                    f'{shape} against a {wall.kind} wall ({wall.label})')
        if liquid and wet_walls and not k.gap:
            raise ContactTableError("liquid.wet_walls", f"liquid.wet_walls = true: the {shape}-{wall.kind} "
                                    f"kernel ({k.name}) gives no gap once the surfaces part")
        rows.append((wall, k))
    mesh = None
    if meshes:
        mesh = MESH_PAIRS.get(shape)
        if mesh is None:
            raise ContactTableError("particles.shape", f'particles.shape = "{shape}": no kernel for {shape} '
                                    f'against mesh walls ([[mesh]], drum.baffles); the contact table has '
                                    f'them for {" and ".join(MESH_PAIRS)}')
    return ContactTable(shape, pair, tuple(rows), mesh)


def for_scene(scene) -> ContactTable:
    """:func:`resolve` for a loaded (or loading) scene."""
    liq = scene.liquid
    return resolve(scene.particles.shape, scene_walls(scene.floor, scene.drum), liquid=liq is not None,
                   wet_walls=bool(liq is not None and liq.wet_walls), meshes=has_meshes(scene.meshes, scene.drum))


def has_meshes(meshes, drum) -> bool:
    """Whether a scene has mesh walls: [[mesh]] entries or [drum.baffles]."""
    return bool(meshes) or (drum is not None and drum.baffles is not None)
