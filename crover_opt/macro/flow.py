"""Flow vectors: the decision variable of OptiGMM (section VI-A, Fig. 5, eqs. 22-23).

A flow path is ``(I_k, I_k+1, ..., I_k+h, I_target)``: a component of the current GMM, then
``h`` GCs each within the transport radius of the one before, then a target component
(reached with the Dijkstra cost Q, so any GC may connect to any target).  A flow variable
``f >= 0`` is the weight sent along one path, and

* ``omega_{k+p} = M_p F`` (eq. 22): the weight of each GC at step ``k + p``;
* ``pi_{k+p-1} = P_p F`` (eq. 23): the weight moved between two GCs of consecutive steps;
* the marginals (9b)-(9g) are ``sum over paths from source i = omega_k^i`` and
  ``sum over paths into target n = omega_targ^n``.

All maps are sparse 0/1 matrices built by vectorised index arithmetic on the CSR graph.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..gmm import GaussianMixture
from .transport import TransportGraph, source_edges

__all__ = ["FlowPaths", "flow_paths", "expand_paths"]


@dataclass(frozen=True, eq=False)
class FlowPaths:
    """The flow paths of one macro step and the linear maps on the flow vector.

    Attributes
    ----------
    paths : (n_flows, h + 2) int array
        Column 0 indexes the source mixture's components, columns 1..h index GCs of C,
        column h + 1 indexes target components.
    cost : (n_flows,) array, the coefficient of each flow in (9a)
    layer_gcs : list of h arrays, the GCs of C present at steps k+1..k+h (GC_{k+p})
    weight_maps : list of h sparse (N_{k+p}, n_flows) matrices M_p (eq. 22)
    pair_index : list of h + 1 (n_pairs, 2) arrays, the (from, to) pairs of each transition
        (source component -> GC, GC -> GC, ..., GC -> target)
    transition_maps : list of h + 1 sparse (n_pairs, n_flows) matrices P_p (eq. 23)
    source, target : the mixtures at step k and the target
    """

    paths: np.ndarray
    cost: np.ndarray
    layer_gcs: list
    weight_maps: list
    pair_index: list
    transition_maps: list
    source: GaussianMixture
    target: GaussianMixture

    @property
    def n_flows(self) -> int:
        return len(self.paths)

    @property
    def horizon(self) -> int:
        return self.paths.shape[1] - 2

    def marginal_constraints(self) -> tuple[sp.csr_matrix, np.ndarray]:
        """``(A, b)`` with ``A F = b`` the source and target marginals (9b), (9e).

        The last target row is left out: it equals the sum of the source rows minus the
        other target rows (both marginals sum to one), and a redundant row would break the
        linear independence (LICQ) the convergence proof uses.
        """
        n_src = self.source.n_components
        n_tgt = self.target.n_components
        cols = np.arange(self.n_flows)
        src = sp.csr_matrix((np.ones(self.n_flows), (self.paths[:, 0], cols)),
                            shape=(n_src, self.n_flows))
        tgt = sp.csr_matrix((np.ones(self.n_flows), (self.paths[:, -1], cols)),
                            shape=(n_tgt, self.n_flows))
        a = sp.vstack([src, tgt[:-1]]).tocsr()
        b = np.concatenate([self.source.weights, self.target.weights[:-1]])
        return a, b

    def weights(self, flows: np.ndarray) -> list[np.ndarray]:
        """``omega_{k+p}`` of each step, a list of h arrays over ``layer_gcs[p-1]``."""
        return [m @ flows for m in self.weight_maps]

    def coupling(self, flows: np.ndarray, step: int = 0) -> np.ndarray:
        """Dense ``pi_{k+step}`` between the components of consecutive steps."""
        pairs = self.pair_index[step]
        values = self.transition_maps[step] @ flows
        rows = np.unique(pairs[:, 0], return_inverse=True)[1]
        cols = np.unique(pairs[:, 1], return_inverse=True)[1]
        out = np.zeros((rows.max() + 1, cols.max() + 1))
        np.add.at(out, (rows, cols), values)
        return out


def expand_paths(paths: np.ndarray, cost: np.ndarray, indptr: np.ndarray,
                 indices: np.ndarray, edge_cost: np.ndarray, weight: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Append every neighbour of each path's last node (CSR graph), adding ``weight * cost``."""
    last = paths[:, -1]
    start = indptr[last]
    degree = indptr[last + 1] - start
    parent = np.repeat(np.arange(len(paths)), degree)
    first_of_parent = np.repeat(np.cumsum(degree) - degree, degree)
    entry = start[parent] + (np.arange(len(parent)) - first_of_parent)
    new_paths = np.column_stack([paths[parent], indices[entry]])
    return new_paths, cost[parent] + weight * edge_cost[entry]


def _sparse_map(layer: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
    ids, inverse = np.unique(layer, return_inverse=True)
    n = len(layer)
    return ids, sp.csr_matrix((np.ones(n), (inverse, np.arange(n))), shape=(len(ids), n))


def flow_paths(source: GaussianMixture, graph: TransportGraph, *, horizon: int,
               lambda_stage: float, lambda_terminal: float,
               min_weight: float = 1e-9) -> FlowPaths:
    """All flow paths of length ``horizon + 2`` from ``source`` and their costs (9a).

    Components of ``source`` lighter than ``min_weight`` are dropped (and the rest
    renormalised): they carry no mass and would only multiply the paths.
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    keep = source.weights > min_weight
    w = source.weights[keep]
    src = GaussianMixture(w / w.sum(), source.means[keep], source.covariances[keep])

    s_indptr, s_indices, s_cost = source_edges(graph, src)
    paths = np.arange(src.n_components)[:, None]
    cost = np.zeros(src.n_components)
    paths, cost = expand_paths(paths, cost, s_indptr, s_indices, s_cost, lambda_stage)
    for _ in range(horizon - 1):
        paths, cost = expand_paths(paths, cost, graph.indptr, graph.indices, graph.edge_cost,
                                   lambda_stage)
    # Terminal hop: every target component, at the Dijkstra cost Q (9a, second sum).
    n_tgt = graph.target.n_components
    last = paths[:, -1]
    q = graph.terminal_cost[last]  # (n_paths, n_tgt)
    reach = np.isfinite(q)
    parent, tgt = np.nonzero(reach)
    paths = np.column_stack([paths[parent], tgt])
    cost = cost[parent] + lambda_terminal * q[parent, tgt]
    if n_tgt == 0 or len(paths) == 0:
        raise ValueError("no flow path reaches the target")

    layer_gcs, weight_maps = [], []
    for p in range(1, horizon + 1):
        ids, m = _sparse_map(paths[:, p])
        layer_gcs.append(ids)
        weight_maps.append(m)
    pair_index, transition_maps = [], []
    n = len(paths)
    for p in range(horizon + 1):
        pairs = paths[:, p:p + 2]
        uniq, inverse = np.unique(pairs, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        pair_index.append(uniq)
        transition_maps.append(sp.csr_matrix((np.ones(n), (inverse, np.arange(n))),
                                             shape=(len(uniq), n)))
    return FlowPaths(paths=paths, cost=cost, layer_gcs=layer_gcs, weight_maps=weight_maps,
                     pair_index=pair_index, transition_maps=transition_maps, source=src,
                     target=graph.target)
