"""Linear algebra the estimators share: SPD inverses, symmetrising, damped normal-equation solves,
sparse normal-matrix assembly, the selected inverse of an arrow matrix, scaled conditioning.

numpy / scipy only, nothing of the estimation problem: the single-trajectory solve (``core.single``),
its error bars (``core.error_bars``), the results and multiple shooting (``core.segments``) build on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.linalg import lapack
from scipy.sparse.linalg import splu

__all__ = ['ArrowInverse', 'SparseAssembler', 'clip_psd', 'conditioning', 'damped_solve',
           'damped_sparse_solve', 'inv_spd', 'noise_gram', 'selected_inverse', 'symmetrised']


def symmetrised(C: np.ndarray) -> np.ndarray:
    """(C + C^T) / 2 of one square matrix."""
    return 0.5 * (C + C.T)


def clip_psd(P: np.ndarray) -> np.ndarray:
    """Stacked covariances (..., n, n) symmetrised, with rounding-level negative eigenvalues set to zero
    so the covariances published are valid; the eigendecomposition only runs when a Cholesky fails."""
    P = 0.5 * (P + np.swapaxes(P, -1, -2))
    try:
        np.linalg.cholesky(P)
        return P
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(P)
        return (V * np.maximum(w, 0.0)[..., None, :]) @ np.swapaxes(V, -1, -2)


def noise_gram(dt: np.ndarray, g: np.ndarray) -> np.ndarray:
    """sum_n dt_n g_n^T g_n for g (N, 3, C): one matrix product instead of an einsum over samples."""
    G = (g * np.sqrt(dt)[:, None, None]).reshape(-1, g.shape[2])
    return G.T @ G


def damped_solve(N: np.ndarray, gradient: np.ndarray, damping: float) -> np.ndarray:
    """The step -(N + damping diag(N))^-1 gradient of dense normal equations (least squares when
    singular)."""
    A = N + damping * np.diag(np.diag(N))
    try:
        return np.linalg.solve(A, -gradient)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, -gradient, rcond=None)[0]


def damped_sparse_solve(N: sp.spmatrix, gradient: np.ndarray, damping: float) -> np.ndarray:
    """The step -(N + damping diag(N) + eps)^-1 gradient of sparse normal equations by a sparse LU
    (eps: 1e-12 of the largest diagonal, against rounding). RuntimeError when exactly singular."""
    d = N.diagonal()
    A = N + sp.diags(damping * d + 1e-12 * max(d.max(), 1e-300))
    return -splu(A.tocsc()).solve(gradient)


class SparseAssembler:
    """Sums J^T J and J^T r of dense row blocks over a few stacked columns into a sparse matrix."""

    def __init__(self, n: int):
        self.n = n
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.data: list[np.ndarray] = []
        self.gradient = np.zeros(n)

    def add(self, J: np.ndarray, r: np.ndarray, cols: np.ndarray) -> None:
        if J.size == 0:
            return
        self.add_block(J.T @ J, cols)
        np.add.at(self.gradient, cols, J.T @ r)

    def add_block(self, block: np.ndarray, cols: np.ndarray) -> None:
        """Add a dense (k, k) block over the stacked columns cols (k,)."""
        self.rows.append(np.repeat(cols, cols.size))
        self.cols.append(np.tile(cols, cols.size))
        self.data.append(block.ravel())

    def matrix(self) -> sp.csc_matrix:
        if not self.rows:
            return sp.csc_matrix((self.n, self.n))
        ij = (np.concatenate(self.rows), np.concatenate(self.cols))
        return sp.coo_matrix((np.concatenate(self.data), ij), shape=(self.n, self.n)).tocsc()



def conditioning(info: np.ndarray, names: list[str], limit: float) -> tuple[float, list[str]]:
    """Condition number of the scaled information matrix (the correlation form D^-1/2 M D^-1/2, so
    units do not matter) and the parameter groups along its eigenvectors weaker than 1/limit of the
    strongest: 'a + b' = a combination the data cannot tell apart."""
    d = np.diag(info)
    with np.errstate(all='ignore'):
        scaled = info * (1.0 / np.sqrt(d))[:, None] * (1.0 / np.sqrt(d))[None, :]
    try:  # an information matrix this far gone has no meaningful eigenvectors: say only that
        eigval, eigvec = np.linalg.eigh(scaled if np.isfinite(scaled).all() else np.full_like(info, np.nan))
    except np.linalg.LinAlgError:
        return float('inf'), []
    groups = []
    for j in np.flatnonzero(eigval < eigval[-1] / limit):
        v = np.abs(eigvec[:, j])
        groups.append(' + '.join(names[i] for i in np.flatnonzero(v > 0.25 * v.max())))
    return float(eigval[-1] / max(eigval[0], 1e-300)), groups



@dataclass
class ArrowInverse:
    """Selected blocks of the inverse of a symmetric arrow matrix: the globals, and per local block j
    its own block, its block with the next local block and its block with the globals."""

    globals: np.ndarray
    own: list[np.ndarray]
    next: list[np.ndarray]  # (L_j, L_j+1), one fewer than own
    cross: list[np.ndarray]  # (L_j, globals)

    def block(self, a: int | None, b: int | None) -> np.ndarray:
        """The block between local blocks a and b (None: the globals), inside the selected pattern."""
        if a is None:
            return self.globals if b is None else self.cross[b].T
        if b is None:
            return self.cross[a]
        if a == b:
            return self.own[a]
        if b == a + 1:
            return self.next[a]
        if a == b + 1:
            return self.next[b].T
        raise ValueError(f'blocks {a} and {b} are outside the selected pattern')


def selected_inverse(M: sp.spmatrix, glob: np.ndarray, local: list[np.ndarray], *,
                     spd: bool = True) -> ArrowInverse:
    """Selected blocks of M^-1 for a symmetric arrow matrix: index sets ``glob`` (dense rows and columns)
    and ``local`` (in order), each local block coupled only to its neighbours and to the globals.

    O(blocks) small dense operations: the block-tridiagonal part A is reduced by the forward sweep
    D_j = A_jj - A_j,j-1 D_j-1^-1 A_j-1,j; the blocks of its inverse come from the backward sweep
    S_j = D_j^-1 + D_j^-1 A_j,j+1 S_j+1 A_j+1,j D_j^-1, S_j,j+1 = -D_j^-1 A_j,j+1 S_j+1 (the RTS
    smoother's recursion), and the globals from the Schur complement G - B^T A^-1 B. ``spd=False``:
    M symmetric and indefinite (every leading block nonsingular), inverted by LU instead of Cholesky.
    """
    inv = inv_spd if spd else np.linalg.inv
    k = len(local)
    G, A, U, B = _arrow_blocks(M, glob, local)
    if k == 0:
        return ArrowInverse(symmetrised(inv(G)), [], [], [])
    D_inv: list[np.ndarray] = []
    y: list[np.ndarray] = []
    for j in range(k):
        D = A[j] - (U[j - 1].T @ D_inv[-1] @ U[j - 1] if j else 0.0)
        y.append(B[j] - (U[j - 1].T @ D_inv[-1] @ y[-1] if j else 0.0))
        D_inv.append(inv(D))
    X = [np.empty(0)] * k  # (A^-1 B)_j
    Sig = [np.empty(0)] * k  # (A^-1)_jj
    Nxt = [np.empty(0)] * (k - 1)  # (A^-1)_j,j+1
    X[-1], Sig[-1] = D_inv[-1] @ y[-1], D_inv[-1]
    for j in range(k - 2, -1, -1):
        X[j] = D_inv[j] @ (y[j] - U[j] @ X[j + 1])
        F = D_inv[j] @ U[j]
        Nxt[j] = -F @ Sig[j + 1]
        Sig[j] = D_inv[j] - Nxt[j] @ F.T
    cov_g = symmetrised(inv(G - sum(b.T @ x for b, x in zip(B, X))))
    XC = [x @ cov_g for x in X]
    own = [symmetrised(sg + xc @ x.T) for sg, x, xc in zip(Sig, X, XC)]
    nxt = [Nxt[j] + XC[j] @ X[j + 1].T for j in range(k - 1)]
    return ArrowInverse(cov_g, own, nxt, [-xc for xc in XC])


def _arrow_blocks(M: sp.spmatrix, glob: np.ndarray, local: list[np.ndarray]
                  ) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """The dense blocks of an arrow matrix in one pass over its entries (slicing a sparse matrix per
    block costs O(size) each, O(size^2) in all): G (globals), A_j (local j), U_j (local j, local j+1)
    and B_j (local j, globals). An entry outside that pattern is a ValueError."""
    coo = M.tocoo()
    coo.sum_duplicates()
    n = M.shape[0]
    block = np.full(n, -2)  # -2: in no index set
    pos = np.zeros(n, dtype=int)
    block[glob], pos[glob] = -1, np.arange(glob.size)
    for j, ix in enumerate(local):
        block[ix], pos[ix] = j, np.arange(ix.size)
    br, bc, pr, pc, v = block[coo.row], block[coo.col], pos[coo.row], pos[coo.col], coo.data
    size = max((ix.size for ix in local), default=0)
    G = np.zeros((glob.size, glob.size))
    A, U = np.zeros((len(local), size, size)), np.zeros((max(len(local) - 1, 0), size, size))
    B = np.zeros((len(local), size, glob.size))
    sel = (br == -1) & (bc == -1)
    G[pr[sel], pc[sel]] = v[sel]
    sel = (br >= 0) & (bc == br)
    A[br[sel], pr[sel], pc[sel]] = v[sel]
    sel = (br >= 0) & (bc == br + 1)
    U[br[sel], pr[sel], pc[sel]] = v[sel]
    sel = (br >= 0) & (bc == -1)
    B[br[sel], pr[sel], pc[sel]] = v[sel]
    known = ((br == -1) & (bc == -1)) | ((br >= 0) & (np.abs(bc - br) <= 1)) | ((br >= 0) & (bc == -1)) \
        | ((br == -1) & (bc >= 0))
    if not known.all() and np.any(v[~known] != 0.0):
        raise ValueError('the matrix has entries outside the arrow pattern of its index sets')
    sizes = [ix.size for ix in local]
    return (G, [A[j, :m, :m] for j, m in enumerate(sizes)],
            [U[j, :sizes[j], :sizes[j + 1]] for j in range(len(local) - 1)],
            [B[j, :m] for j, m in enumerate(sizes)])


def inv_spd(M: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite block (pseudo-inverse when singular)."""
    M = 0.5 * (M + M.T)
    factor, info = lapack.dpotrf(M, lower=True)
    if info == 0:
        inv, info = lapack.dpotri(factor, lower=True)  # from the factor: n^3 / 3, not a solve with I
        if info == 0:
            return np.tril(inv) + np.tril(inv, -1).T
    return np.linalg.pinv(M, hermitian=True)


