# Shared plain-C types of the contact kernels.  Everything here is POD so kernels stay
# `noexcept nogil` and the engine keeps one flat array of each.
#
# Frames: a body's orientation is passed as its body->world rotation matrix R, row-major
# (R[3*i + j]), so  world = x + R @ body.  Tablet body frame: symmetry axis = body z.

# Features of a tablet (docs/physics.md §1-2).  A sphere is a single FEAT_SPHERE, a capsule
# a single FEAT_CAPSULE (its contacts are PAIR_PATCH_PATCH unless a tablet rim is
# involved); walls are FEAT_PLANE, FEAT_DRUM or FEAT_TRIANGLE (one triangle of a mesh).
cdef enum:
    FEAT_TOP_CAP = 0      # cap sphere centred at (0,0,-Z), radius R2 (flat face if flat)
    FEAT_BAND = 1         # band sphere centred at the body centre, radius R1
    FEAT_BOTTOM_CAP = 2   # cap sphere centred at (0,0,+Z)
    FEAT_TOP_RIM = 3      # circle radius L3/2 at z = +L1/2
    FEAT_BOTTOM_RIM = 4   # circle radius L3/2 at z = -L1/2
    FEAT_SPHERE = 5
    FEAT_PLANE = 6
    FEAT_DRUM = 7
    FEAT_CAPSULE = 8      # a capsule (spherocylinder): segment body z in [-l, l] plus ball r
    FEAT_TRIANGLE = 9     # a mesh-wall triangle (_triangle.pxd)

# Which part of a triangle a particle touches (_triangle.pxd, its `where` output).
cdef enum:
    TRI_FACE = 0
    TRI_EDGE0 = 1         # v0-v1
    TRI_EDGE1 = 2         # v1-v2
    TRI_EDGE2 = 3         # v2-v0
    TRI_VERT0 = 4
    TRI_VERT1 = 5
    TRI_VERT2 = 6
    TRI_BOUNDARY = -2     # the plane is reached outside the face; the edges not searched

# tablet_triangle's `edges` argument: bits 0-2 search edges 0-2; TRI_SKIP_FACE skips the
# face test (core/_mesh.pxi searches only the edges a mesh contact can be kept on)
cdef enum:
    TRI_ALL_EDGES = 7
    TRI_SKIP_FACE = 8

# Feature-pair classes counted per frame (HDF5 /contacts/counts columns).
cdef enum:
    PAIR_PATCH_PATCH = 0  # cap/band vs cap/band (or vs sphere/plane/drum)
    PAIR_RIM_PATCH = 1    # a rim against a cap, band, sphere, plane or drum wall
    PAIR_RIM_RIM = 2
    N_PAIR_CLASSES = 3

# The rim's region of directions split into this many latitude bands for the tighter
# lower bounds of the narrow-phase certificate (_tablet.pxd, _tt_refined_lb).
cdef enum:
    RIM_SUBZONES = 8

cdef struct TabletShape:
    double R1            # band-sphere radius, sqrt((L3/2)^2 + (L1/2)^2)
    double R2            # cap-sphere radius ((L3/2)^2 + h^2)/(2h); 0 when flat
    double Z             # cap-sphere centre distance from the tablet centre (R2 - L2/2)
    double rim_radius    # L3/2
    double half_edge     # L1/2: the rims lie at z = +-half_edge
    double half_center   # L2/2
    double cos_beta      # cap region of directions: +-n_z >= cos_beta   (sin beta = L3/(2 R2))
    double sin_alpha     # band region of directions: |n_z| <= sin_alpha (tan alpha = L1/L3)
    double cos_alpha     # r / R1 and r / R2 (0 when flat): sqrt(1 - c^2) at the rim region's
    double sin_beta      #   ends (filled by tablet_shape_finish)
    double bounding_radius
    int flat             # 1 for flat faces (L2 == L1): caps are the planes z = +-half_edge
    # top rim's region sin_alpha <= c <= cos_beta cut into RIM_SUBZONES bands [lo, hi] of
    # c = n.axis, equal in latitude; in each, c -> u c + rho is the chord of the rim's
    # support h(c) = half_edge c + rim_radius sqrt(1 - c^2) (tablet_shape_finish fills
    # these; the bottom rim is the mirror image)
    double rim_sub_u[RIM_SUBZONES]
    double rim_sub_rho[RIM_SUBZONES]
    double rim_sub_lo[RIM_SUBZONES]
    double rim_sub_hi[RIM_SUBZONES]
    # the certificate's constants (_tablet.pxd, tablet_tablet_cached), from the fields above:
    # the rim chord bound's r p and r q (chord_rp < -1e299: no certificate for this shape)
    # and K, the largest axial offset of a bounding ball's centre (its drift bound)
    double chord_rp
    double chord_rq
    double drift_K
    # per tablet feature (FEAT_TOP_CAP .. FEAT_BOTTOM_RIM), so the kernels look them up
    # instead of branching on the feature: Contact.radius_* of the feature, and a patch's
    # ball (centre offset along the axis, radius; 0 for the rims)
    double feat_radius[5]
    double ball_u[5]
    double ball_R[5]

cdef struct CapsuleShape:
    double radius          # r = diameter / 2
    double half_segment    # l = length/2 - r: the axis segment is body z in [-l, l]
    double bounding_radius # length / 2 (length overall, cap to cap; length >= diameter)

cdef struct Contact:
    double depth         # overlap (> 0 in contact); for nearby separated pairs -gap
    double normal[3]     # unit, world frame, pointing from body A into body B (or into the wall)
    double point[3]      # contact point, world frame: midway between the two surface points
    double radius_a      # local radius of curvature of A's touching feature (for liquid bridges);
    double radius_b      #   0 means "sharp" (rim), a negative value a concave surface (drum wall),
                         #   1e300 a plane
    int feature_a        # FEAT_* of A
    int feature_b        # FEAT_* of B
    int pair_class       # PAIR_*
