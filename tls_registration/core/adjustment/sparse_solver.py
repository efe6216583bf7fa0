"""The sparse solver of the normal equations: block Cholesky factorisation with 6x6 blocks and the block
selected inverse.

The normal matrix ``N = A^T A`` of the adjustment has one 6x6 block per unknown (a scan pose, or a target
padded to 6); its block pattern is the graph of the network (a block (a, b) is non-zero where an
observation connects a and b).  :class:`BlockSymbolic` orders the blocks to reduce fill (minimum degree on
the block graph) and finds the block pattern of the Cholesky factor ``L`` once per pattern;
:class:`BlockFactor` factors ``N = L L^T`` numerically (SuperLU without pivoting in that order), solves
with it, and computes ``Z = N^-1`` on the block pattern of ``L`` by the Takahashi recursion

    Z_SJ = -Z_SS L_SJ L_JJ^-1,    Z_JJ = L_JJ^-T L_JJ^-1 - L_JJ^-T L_SJ^T Z_SJ

(column J of L with its below-diagonal pattern S, from the last column to the first): every diagonal block
and every block of an observed pair of Q_xx without a dense inverse.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["BlockFactor", "BlockSymbolic", "block_graph_ordering"]


def block_graph_ordering(nb: int, brow: np.ndarray, bcol: np.ndarray) -> np.ndarray:
    """Minimum-degree ordering of the block graph (SuperLU's MMD on A^T + A of the block pattern)."""
    if nb <= 2:
        return np.arange(nb)
    G = sp.coo_matrix((np.ones(len(brow)), (brow, bcol)), shape=(nb, nb)).tocsc()
    G = G + G.T + sp.eye(nb) * (nb + 1.0)  # strictly diagonally dominant -> no pivoting
    lu = spla.splu(G.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return np.argsort(np.asarray(lu.perm_c))  # perm_c maps old -> new position


class BlockSymbolic:
    """The symbolic part of a block Cholesky factorisation with 6x6 blocks: the fill-reducing block
    ordering, the block pattern of L (elimination on the block graph) and the gather indices of the
    Takahashi recursion.  Depends only on the block pattern of N, so one Gauss-Newton solve (and every
    later solve with the same observations) computes it once and reuses it for every numeric factor."""

    B = 6

    def __init__(self, nb: int, br: np.ndarray, bc: np.ndarray):
        B = self.B
        key = np.unique(np.concatenate([br * nb + bc, bc * nb + br, np.arange(nb) * (nb + 1)]))
        br, bc = key // nb, key % nb
        self.nb = nb
        self.pattern = key
        perm = block_graph_ordering(nb, br, bc)  # new position -> old block
        self.perm = perm
        iperm = np.empty(nb, int)
        iperm[perm] = np.arange(nb)
        self.iperm = iperm
        self.sperm = (perm[:, None] * B + np.arange(B)).ravel()
        # symbolic block pattern of L (elimination on the block graph)
        nbp_r, nbp_c = iperm[br], iperm[bc]
        low = nbp_r > nbp_c
        adj = [[] for _ in range(nb)]
        for r, c in zip(nbp_r[low].tolist(), nbp_c[low].tolist()):
            adj[c].append(r)
        struct: list[np.ndarray] = [None] * nb
        children = [[] for _ in range(nb)]
        for j in range(nb):
            s = set(adj[j])
            for ch in children[j]:
                s.update(x for x in struct[ch] if x > j)
            lst = sorted(s)
            struct[j] = np.array(lst, dtype=int)
            if lst:
                children[lst[0]].append(j)
        self.struct = struct
        self.colptr = np.zeros(nb + 1, int)
        self.colptr[1:] = np.cumsum([len(x) for x in struct])
        # storage keys of the off-diagonal block pattern, in storage order (column-major, rows sorted)
        self.keys = np.concatenate([j * nb + st for j, st in enumerate(struct)] or [np.zeros(0, int)])
        self._gather = None

    @classmethod
    def of_matrix(cls, N: sp.spmatrix) -> BlockSymbolic:
        coo = sp.coo_matrix(N)
        nb = N.shape[0] // cls.B
        return cls(nb, coo.row // cls.B, coo.col // cls.B)

    def position(self, key: np.ndarray) -> np.ndarray:
        """Storage positions of off-diagonal blocks (column * nb + row, row below column)."""
        pos = np.searchsorted(self.keys, key)
        if np.any(pos >= len(self.keys)) or np.any(self.keys[np.minimum(pos, len(self.keys) - 1)] != key):
            raise np.linalg.LinAlgError("block factor: fill outside the symbolic pattern")
        return pos

    def gather(self) -> list:
        """Per column j of L: the storage positions of the blocks Z[S_b, S_a] (a < b) of its pattern S."""
        if self._gather is None:
            nb, tri, pairs, keys = self.nb, {}, [], []
            for j in range(nb):
                S = self.struct[j]
                s = len(S)
                if s < 2:
                    pairs.append(None)
                    continue
                if s not in tri:
                    tri[s] = np.triu_indices(s, 1)
                ia, ib = tri[s]
                pairs.append((ia, ib))
                keys.append(S[ia] * nb + S[ib])
            pos = self.position(np.concatenate(keys)) if keys else np.zeros(0, int)
            out, o = [], 0
            for p in pairs:
                if p is None:
                    out.append(None)
                    continue
                m = len(p[0])
                out.append((p[0], p[1], pos[o : o + m]))
                o += m
            self._gather = out
        return self._gather


class BlockFactor:
    """Block Cholesky N = L L^T of a symmetric positive definite matrix with 6x6 blocks, its solves, and
    the Takahashi selected inverse on the block pattern of L (which contains the pattern of N).
    ``symbolic``: a :class:`BlockSymbolic` of N's block pattern (or a superset) to reuse."""

    B = 6

    def __init__(self, N: sp.spmatrix, symbolic: BlockSymbolic | None = None):
        B = self.B
        N = sp.csc_matrix(N)
        n = N.shape[0]
        nb = n // B
        self.n, self.nb = n, nb
        sym = symbolic if symbolic is not None else BlockSymbolic.of_matrix(N)
        self.sym = sym
        self.perm, self.iperm, self.sperm = sym.perm, sym.iperm, sym.sperm
        self.struct, self._colptr, self._keys = sym.struct, sym.colptr, sym.keys
        Np = N[self.sperm][:, self.sperm].tocsc()
        try:
            lu = spla.splu(
                Np, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True, "Equil": False}
            )
        except RuntimeError as e:  # SuperLU: "Factor is exactly singular"
            raise np.linalg.LinAlgError(f"normal matrix singular (datum defect?): {e}") from None
        if not (np.all(lu.perm_r == np.arange(n)) and np.all(lu.perm_c == np.arange(n))):
            raise np.linalg.LinAlgError("block factor: unexpected pivoting")
        self.lu = lu
        d = lu.U.diagonal()
        if np.any(d <= 0):
            raise np.linalg.LinAlgError("normal matrix is not positive definite (datum defect?)")
        self.sqrt_d = np.sqrt(d)
        self.Loff = self.Ldiag = None

    def _blocks_of_L(self):
        """Numeric blocks of the Cholesky factor from SuperLU's L (unit) and D (only the selected
        inverse needs them)."""
        if self.Loff is not None:
            return
        B, nb = self.B, self.nb
        L = sp.csc_matrix(self.lu.L)
        c = np.repeat(np.arange(L.shape[1]), np.diff(L.indptr))
        r, v = L.indices, L.data * self.sqrt_d[c]
        nnzb = self._colptr[-1]
        self.Loff = np.zeros((nnzb, B, B))
        self.Ldiag = np.zeros((nb, B, B))
        rb, cb = r // B, c // B
        diag = rb == cb
        self.Ldiag[cb[diag], r[diag] % B, c[diag] % B] = v[diag]
        off = ~diag
        if np.any(off):
            pos = self.sym.position(cb[off] * nb + rb[off])
            self.Loff[pos, r[off] % B, c[off] % B] = v[off]

    def solve(self, b: np.ndarray) -> np.ndarray:
        bp = b[self.sperm]
        xp = self.lu.solve(bp)
        x = np.empty_like(xp)
        x[self.sperm] = xp
        return x

    def selected_inverse(self) -> np.ndarray:
        """Z = N^-1 on the block pattern of L (Takahashi recursion).  Returns the diagonal blocks (nb, 6, 6)
        in the original block order; :meth:`block` and :meth:`blocks` then give any block of the pattern
        (both orders, through transposition)."""
        self._blocks_of_L()
        nb, B = self.nb, self.B
        Zdiag = np.zeros((nb, B, B))
        Zoff = np.zeros_like(self.Loff)
        Linv = np.linalg.inv(self.Ldiag)  # (nb, 6, 6)
        cp = self._colptr
        struct = self.struct
        gather = self.sym.gather()
        for j in range(nb - 1, -1, -1):
            S = struct[j]
            LiJ = Linv[j]
            base = LiJ.T @ LiJ
            s = len(S)
            if s == 0:
                Zdiag[j] = base
                continue
            LSJ = self.Loff[cp[j] : cp[j + 1]]  # (s, 6, 6)
            # gather Z[S, S] (6s x 6s)
            ZSS = np.empty((s, s, B, B))
            ar = np.arange(s)
            ZSS[ar, ar] = Zdiag[S]
            g = gather[j]
            if g is not None:
                ia, ib, pos = g
                blk = Zoff[pos]  # Z[S_b, S_a]
                ZSS[ib, ia] = blk
                ZSS[ia, ib] = np.transpose(blk, (0, 2, 1))
            Zm = ZSS.transpose(0, 2, 1, 3).reshape(s * B, s * B)
            Lm = LSJ.reshape(s * B, B)
            ZSJ = -(Zm @ Lm) @ LiJ  # (6s, 6)
            Zoff[cp[j] : cp[j + 1]] = ZSJ.reshape(s, B, B)
            Zjj = base - LiJ.T @ (Lm.T @ ZSJ)
            Zdiag[j] = 0.5 * (Zjj + Zjj.T)
        self._Zdiag, self._Zoff = Zdiag, Zoff
        # back to the original block order
        out_diag = Zdiag[self.iperm]
        return out_diag

    def block(self, a: int, b: int) -> np.ndarray:
        """Z block (a, b) in original block numbering; must lie in the pattern (after selected_inverse)."""
        pa, pb = self.iperm[a], self.iperm[b]
        if pa == pb:
            return self._Zdiag[pa]
        if pa < pb:
            return self.block(b, a).T
        S = self.struct[pb]
        loc = np.searchsorted(S, pa)
        if loc >= len(S) or S[loc] != pa:
            raise KeyError((a, b))
        return self._Zoff[self._colptr[pb] + loc]

    def blocks(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`block` for arrays of block pairs."""
        out = np.empty((len(a), self.B, self.B))
        pa, pb = self.iperm[a], self.iperm[b]
        same = pa == pb
        out[same] = self._Zdiag[pa[same]]
        swap = pa < pb
        lo = np.where(swap, pb, pa)  # row (larger position)
        hi = np.where(swap, pa, pb)  # column (smaller position)
        idx = np.nonzero(~same)[0]
        if len(idx):
            key = hi[idx] * self.nb + lo[idx]
            pos = np.searchsorted(self._keys, key)
            if np.any(pos >= len(self._keys)) or np.any(self._keys[np.minimum(pos, len(self._keys) - 1)] != key):
                raise KeyError("block pair outside the pattern of the factor")
            blk = self._Zoff[pos]
            sw = swap[idx]
            blk[sw] = np.transpose(blk[sw], (0, 2, 1))
            out[idx] = blk
        return out
