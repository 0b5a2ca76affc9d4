"""Edge-face adjacency of triangle meshes: closedness, winding consistency, silhouettes.

Everything is vectorised numpy over unique sorted edge keys (``lo * V + hi``, int64). An
undirected edge is the vertex pair ``(lo, hi)`` with ``lo < hi``; a face *traverses* its
edge ``i`` from vertex ``i`` to vertex ``(i + 1) % 3``, with sign +1 when that is
``lo -> hi`` and -1 otherwise.

Silhouettes are found with *net directed multiplicity*: every face given an orientation
``o`` (+1 as wound, -1 flipped, 0 left out) adds ``o * sign`` to each of its edges. An edge
whose net is 0 is interior to the oriented faces (the side quads its faces would extrude
cancel exactly, +1 and -1 in the stencil); an edge with net ``k != 0`` is a silhouette
edge traversed ``|k|`` times in the direction of the sign of ``k``. For the lit faces of a
closed, consistently wound mesh this is the classic rule (an edge between a light-facing
and a non-light-facing triangle); for any other triangle set it still gives exactly the
sum of the per-triangle volumes, with only the cancelling sides removed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class EdgeTopology:
    """Edge-face adjacency of one triangle mesh.

    Attributes
    ----------
    edges : (E, 2) int64
        Unique undirected edges, each ``(lo, hi)`` with ``lo < hi``, sorted.
    face_edges : (F, 3) int64
        Index into ``edges`` of each face's edge ``i`` (vertex ``i`` to ``(i + 1) % 3``).
    face_edge_sign : (F, 3) int8
        +1 where the face traverses that edge ``lo -> hi``, -1 where ``hi -> lo``.
    edge_face_count : (E,) int64
        How many faces use each edge.
    edge_net_winding : (E,) int64
        Sum of ``face_edge_sign`` over the faces of each edge: 0 for an edge of two
        consistently wound faces.
    """

    edges: np.ndarray
    face_edges: np.ndarray
    face_edge_sign: np.ndarray
    edge_face_count: np.ndarray
    edge_net_winding: np.ndarray

    @property
    def open_edges(self) -> int:
        """Edges used by exactly one face (a boundary of the surface)."""
        return int(np.count_nonzero(self.edge_face_count == 1))

    @property
    def non_manifold_edges(self) -> int:
        """Edges used by more than two faces."""
        return int(np.count_nonzero(self.edge_face_count > 2))

    @property
    def inconsistent_edges(self) -> int:
        """Two-face edges whose faces both traverse them the same way (winding flips)."""
        return int(np.count_nonzero((self.edge_face_count == 2) & (self.edge_net_winding != 0)))

    @property
    def closed(self) -> bool:
        """Every edge is shared by exactly two faces (a closed 2-manifold surface)."""
        return bool(len(self.edges)) and bool(np.all(self.edge_face_count == 2))

    @property
    def consistently_wound(self) -> bool:
        """Closed, and every edge is traversed once each way: outward normals agree."""
        return self.closed and self.inconsistent_edges == 0


def weld_vertices(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices with bit-identical positions (seams of UV or normal splits).

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int

    Returns
    -------
    welded_vertices : (U, 3) float, same dtype as ``vertices``
    welded_faces : (F, 3) int64
        ``faces`` renumbered into ``welded_vertices``.
    """
    vertices = np.ascontiguousarray(vertices) + 0.0  # + 0.0 turns -0.0 into 0.0
    rows = vertices.view(np.dtype((np.void, vertices.dtype.itemsize * vertices.shape[1])))
    _, first, inverse = np.unique(rows.ravel(), return_index=True, return_inverse=True)
    return vertices[first], inverse.reshape(-1)[np.asarray(faces, np.int64)]


def edge_topology(faces: np.ndarray) -> EdgeTopology:
    """The edge-face adjacency of ``faces``.

    Parameters
    ----------
    faces : (F, 3) int
        Vertex indices per triangle, in winding order.
    """
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    start = faces
    end = np.roll(faces, -1, axis=1)
    lo, hi = np.minimum(start, end), np.maximum(start, end)
    sign = np.where(start < end, 1, -1).astype(np.int8)
    stride = int(faces.max()) + 1 if faces.size else 1
    keys, inverse = np.unique(lo.ravel() * stride + hi.ravel(), return_inverse=True)
    edges = np.stack([keys // stride, keys % stride], axis=1)
    inverse = inverse.reshape(-1)
    count = np.bincount(inverse, minlength=len(edges)).astype(np.int64)
    net = np.bincount(inverse, weights=sign.ravel(), minlength=len(edges))
    return EdgeTopology(
        edges=edges.reshape(-1, 2).astype(np.int64),
        face_edges=inverse.reshape(faces.shape),
        face_edge_sign=sign,
        edge_face_count=count,
        edge_net_winding=np.rint(net).astype(np.int64),
    )


def silhouette_edges(topology: EdgeTopology, orientation: np.ndarray) -> np.ndarray:
    """Directed silhouette edges of the faces selected and oriented by ``orientation``.

    Parameters
    ----------
    topology : EdgeTopology
    orientation : (F,) int
        Per face: +1 counts the face as wound, -1 flipped, 0 leaves it out. For the classic
        silhouette w.r.t. a light: 1 for light-facing faces, 0 for the rest.

    Returns
    -------
    edges : (S, 2) int64
        Vertex pairs ``(a, b)``, each traversed ``a -> b`` in the winding of the oriented
        faces it bounds; an edge with net multiplicity ``k`` appears ``|k|`` times.
    """
    orientation = np.asarray(orientation, np.int64)
    weights = (orientation[:, None] * topology.face_edge_sign).ravel()
    net = np.rint(
        np.bincount(topology.face_edges.ravel(), weights=weights, minlength=len(topology.edges))
    ).astype(np.int64)
    chosen = np.flatnonzero(net)
    directed = np.where(
        (net[chosen] > 0)[:, None], topology.edges[chosen], topology.edges[chosen][:, ::-1]
    )
    return np.repeat(directed, np.abs(net[chosen]), axis=0)


def face_normals(triangles: np.ndarray) -> np.ndarray:
    """Unnormalised winding-order normals.

    Parameters
    ----------
    triangles : (F, 3, 3) float
        Vertex positions per face.

    Returns
    -------
    normals : (F, 3) float64
        ``(b - a) x (c - a)``: twice the area, pointing out of the counter-clockwise side.
    """
    t = np.asarray(triangles, np.float64)
    return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
