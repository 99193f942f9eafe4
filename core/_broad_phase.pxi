# The broad phase (stage "neighbours"): a cell list, then the sorted Verlet pair list of
# bodies (or clump members) within the cutoff, with the pair history merged across
# rebuilds; and each body's walls in reach until the next build.  Included by _engine.pyx:
# each function takes the Engine first.

cdef void _keep_pairs(Engine self, int count, bint save) noexcept nogil:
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

cdef int _rebuild(Engine self) noexcept nogil:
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
        _near_walls(self)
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
    _keep_pairs(self, old_n, True)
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
                                    _keep_pairs(self, old_n, False)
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
    _near_walls(self)
    _split_pairs(self)
    self.rebuilds += 1
    return STATUS_OK

cdef void _split_pairs(Engine self) noexcept nogil:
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

cdef void _near_walls(Engine self) noexcept nogil:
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
                    _clear_wall_history(self, i, w)
        self.wall_near[i] = m
