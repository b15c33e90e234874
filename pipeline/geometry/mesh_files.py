"""Reading, checking, repairing and writing triangle meshes.

Input meshes must be closed, consistently oriented 2-manifolds: the carving Boolean needs a
solid. A mesh that is inside out is turned the right way (and the caller is told); one with
holes is an error unless ``repair`` caps them with flat fans around each hole's centroid. Cracked
meshes are written with their face provenance: PLY gets a per-face ``crack`` property (1 on crack
walls), OBJ two groups (``surface`` and ``crack``), glTF two meshes of those names.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.atomic import writable_problem, write_atomically
from pipeline.errors import MeshError
from pipeline.geometry.surface import SurfaceMesh, signed_volume
from pipeline.geometry.weld import WELD_TOLERANCE, collapsed_faces, weld_labels

READ_SUFFIXES = (".off", ".ply", ".obj", ".stl", ".glb", ".gltf")
WRITE_SUFFIXES = (".ply", ".obj", ".glb")


@dataclass(frozen=True)
class LoadedMesh:
    """A checked input mesh.

    Attributes:
        mesh: the surface, outward oriented.
        flipped: it was inside out and has been turned.
        capped_faces: ``(m,)`` bool, faces added by ``repair`` to close holes.
        holes: number of holes that were capped.
        stitched: boundary points merged with another on the same spot by ``repair`` (seams an
            exporter left open: zero-width slits that a fan would cap into two touching sheets).
    """

    mesh: SurfaceMesh
    flipped: bool
    capped_faces: np.ndarray
    holes: int
    stitched: int = 0

    @property
    def repair_notice(self) -> str | None:
        """What ``repair`` did, for the user (None when it did nothing)."""
        if not self.holes:
            return None
        stitched = f", after joining {self.stitched} rim point(s) that lay on another" if self.stitched else ""
        return f"--repair capped {self.holes} hole(s) with flat fans{stitched}"


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """The holes of a mesh: each a loop of vertex indices following its boundary half-edges.

    A rim that passes through one point twice (a figure-eight, once :func:`stitch_seams` has
    merged the two points on one spot) gives two simple loops, split there: a fan over each then
    closes the point to a manifold one, where one fan over both would pinch it.
    """
    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    edges = set(zip(a.tolist(), b.tolist()))
    outgoing: dict[int, list[int]] = {}
    for x, y in sorted((x, y) for x, y in edges if (y, x) not in edges):
        outgoing.setdefault(x, []).append(y)
    loops: list[np.ndarray] = []
    for start in sorted(outgoing):
        while outgoing.get(start):
            path, where = [start], {start: 0}
            node = start
            while outgoing.get(node):
                node = outgoing[node].pop(0)
                if node in where:
                    # Closed a cycle: it is a loop; the walk goes on from where it closed.
                    cut = where[node]
                    loops.append(np.array(path[cut:], dtype=np.int64))
                    for vertex in path[cut + 1:]:
                        del where[vertex]
                    path = path[:cut + 1]
                    if node == start and len(path) == 1:
                        break
                else:
                    where[node] = len(path)
                    path.append(node)
            else:
                if len(path) > 1:
                    loops.append(np.array(path, dtype=np.int64))  # a rim that does not close
    return loops


def stitch_seams(mesh: SurfaceMesh, tolerance: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Merge boundary points of ``mesh`` that lie within ``tolerance`` of each other where that
    closes the mesh along them: an open seam (two rims on one line) becomes interior edges instead
    of a slit, a rim through one point twice (two vertices) passes one vertex twice.

    Measured on the CGAL elephant with holes: 65 of its rim points sit exactly on another; capped
    with fans, each pair was two sheets touching, which an importer's weld pinched (65 edges shared
    by four faces). A group whose merge would make an edge shared by more than two faces, or run one
    way twice, stays apart (and its hole is capped).

    Returns:
        ``vertices (n', 3)``, ``faces (m', 3)`` and the number of points merged away.
    """
    vertices, faces = mesh.vertices, mesh.faces
    open_face, open_edge = np.nonzero(mesh.neighbours < 0)
    rim = np.unique(np.concatenate([faces[open_face, open_edge], faces[open_face, (open_edge + 1) % 3]]))
    rim_labels = weld_labels(vertices[rim], tolerance)
    if rim_labels is None:
        return vertices, faces, 0
    # One label per vertex: the rim's groups, every other point a group of its own.
    labels = np.arange(len(vertices)) + len(rim)
    labels[rim] = rim_labels
    _, labels = np.unique(labels, return_inverse=True)
    # Each group merges into its smallest point.
    representative = np.full(labels.max() + 1, len(vertices))
    np.minimum.at(representative, labels, np.arange(len(vertices)))
    allowed = np.bincount(labels) > 1
    for _ in range(int(allowed.sum())):
        merged_to = np.where(allowed[labels], representative[labels], np.arange(len(vertices)))
        new_faces = merged_to[faces]
        bad = collapsed_faces(new_faces) | _faces_on_bad_edges(new_faces, len(vertices))
        if not bad.any():
            used, compact = np.unique(new_faces, return_inverse=True)
            return vertices[used], compact.reshape(-1, 3), int(len(np.unique(faces)) - len(used))
        refused = np.unique(labels[faces[bad].ravel()])
        refused = refused[allowed[refused]]
        if len(refused) == 0:
            break  # what is bad was not made by a merge
        allowed[refused] = False
    return vertices, faces, 0


def _faces_on_bad_edges(faces: np.ndarray, vertex_count: int) -> np.ndarray:
    """``(m,)`` faces with an edge shared by more than two faces or run the same way twice."""
    a, b = faces.ravel(), np.roll(faces, -1, axis=1).ravel()
    n = vertex_count + 1
    undirected = np.minimum(a, b) * n + np.maximum(a, b)
    _, inverse, counts = np.unique(undirected, return_inverse=True, return_counts=True)
    _, directed_inverse, directed_counts = np.unique(a * n + b, return_inverse=True, return_counts=True)
    bad_edge = (counts[inverse] > 2) | (directed_counts[directed_inverse] > 1)
    return bad_edge.reshape(-1, 3).any(axis=1)


def cap_holes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Close every hole with a fan around its centroid.

    Returns:
        ``vertices (n', 3)``, ``faces (m', 3)``, ``capped (m',)`` bool for the new faces, and the
        number of holes closed.
    """
    loops = boundary_loops(faces)
    new_vertices, new_faces = [vertices], [faces]
    count = len(vertices)
    for loop in loops:
        centre = vertices[loop].mean(axis=0)
        new_vertices.append(centre[None])
        # The boundary half-edge x -> y belongs to a face; the cap runs it the other way, y -> x.
        nxt = np.roll(loop, -1)
        new_faces.append(np.column_stack([nxt, loop, np.full(len(loop), count)]))
        count += 1
    all_faces = np.concatenate(new_faces)
    capped = np.zeros(len(all_faces), dtype=bool)
    capped[len(faces):] = True
    return np.concatenate(new_vertices), all_faces, capped, len(loops)


def mis_wound_faces(faces: np.ndarray) -> np.ndarray:
    """Faces wound against the rest: ``(k,)`` indices, sorted.

    In a consistently oriented closed mesh every directed edge appears once; a face wound the
    other way repeats the directed edges of its neighbours. Each repeated edge is blamed on the
    face of the minority orientation of its component (the fewest faces to turn).
    """
    faces = np.asarray(faces, dtype=np.int64)
    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    n = int(faces.max()) + 1 if len(faces) else 1
    key = np.sort(a * n + b)
    same = key[1:] == key[:-1]
    if not same.any():
        return np.zeros(0, dtype=np.int64)
    # Faces on either side of a repeated directed edge disagree; flood orientation from face 0 of
    # each component over the undirected edges, then report the faces whose winding disagrees.
    face_of = np.repeat(np.arange(len(faces)), 3)
    undirected = np.minimum(a, b) * n + np.maximum(a, b)
    order = np.argsort(undirected, kind="stable")
    pairs = order.reshape(-1, 2) if len(order) % 2 == 0 and np.all(undirected[order][0::2] == undirected[order][1::2]) else None
    if pairs is None:
        return np.zeros(0, dtype=np.int64)  # not a closed 2-manifold: reported by the edge checks instead
    f0, f1 = face_of[pairs[:, 0]], face_of[pairs[:, 1]]
    agree = a[pairs[:, 0]] != a[pairs[:, 1]]  # opposite directions: consistent
    neighbours: list[list[tuple[int, bool]]] = [[] for _ in range(len(faces))]
    for x, y, ok in zip(f0.tolist(), f1.tolist(), agree.tolist()):
        neighbours[x].append((y, ok))
        neighbours[y].append((x, ok))
    sign = np.zeros(len(faces), dtype=np.int8)
    wrong: list[int] = []
    for seed in range(len(faces)):
        if sign[seed]:
            continue
        sign[seed] = 1
        component, stack = [seed], [seed]
        while stack:
            face = stack.pop()
            for other, ok in neighbours[face]:
                if not sign[other]:
                    sign[other] = sign[face] if ok else -sign[face]
                    component.append(other)
                    stack.append(other)
        members = np.array(component)
        minority = -1 if (sign[members] == -1).sum() <= (sign[members] == 1).sum() else 1
        wrong.extend(members[sign[members] == minority].tolist())
    return np.array(sorted(wrong), dtype=np.int64)


def read_triangle_off(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """A plain triangle OFF file read with numpy alone: ``vertices (n, 3)``, ``faces (m, 3)``.

    Returns None for anything else (polygons, colours, comments inside the data, a malformed
    file), which then goes to trimesh's general reader and its messages. trimesh's OFF reader
    splits every line in Python: 0.85 s of a 0.96 s bunny load (75k faces); numpy's C text
    parser (``loadtxt``) takes 0.05 s, half of splitting the text in Python and converting tokens.
    """
    try:
        raw = path.read_bytes()
    except OSError:
        return None
    lines = raw.split(b"\n", 2)
    if not raw.isascii() or len(lines) < 3 or lines[0].strip() != b"OFF" or b"#" in raw:
        return None
    try:
        counts = [int(t) for t in lines[1].split()]
        if len(counts) != 3 or min(counts) < 0:
            return None
        n_vertices, n_faces = counts[0], counts[1]
        body = io.BytesIO(lines[2])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # loadtxt warns about blank lines it skips
            vertices = np.loadtxt(body, dtype=np.float64, max_rows=n_vertices, ndmin=2)
            face_table = np.loadtxt(body, dtype=np.int64, max_rows=n_faces, ndmin=2)
            rest = body.read()
    except ValueError:
        return None  # rows of another length (colours, polygons) or text that is no number
    if vertices.shape != (n_vertices, 3) or face_table.shape != (n_faces, 4) or rest.strip():
        return None  # a truncated file, or more than the header says
    if not np.all(face_table[:, 0] == 3):
        return None
    return vertices, np.ascontiguousarray(face_table[:, 1:])


def load_mesh(path: Path, repair: bool = False) -> LoadedMesh:
    """Read and check a mesh file.

    Raises:
        MeshError: unreadable or unknown format, NaN or infinite vertices, degenerate faces,
            non-manifold edges, or holes (without ``repair``); each message names the file.
    """
    path = Path(path)
    if path.suffix.lower() not in READ_SUFFIXES:
        raise MeshError(f"{path}: unknown mesh format {path.suffix!r}; use one of {', '.join(READ_SUFFIXES)}")
    if not path.is_file():
        raise MeshError(f"{path}: no such file")
    triangles = read_triangle_off(path) if path.suffix.lower() == ".off" else None
    if triangles is not None:
        vertices, faces = triangles
    else:
        import trimesh  # heavy (1.5 s to import): only the general reader needs it

        try:
            loaded = trimesh.load(path, process=False, force="mesh")
        except Exception as error:  # trimesh raises many types for broken files
            raise MeshError(f"{path}: cannot read the mesh: {error}") from None
        vertices = np.asarray(loaded.vertices, dtype=np.float64)
        faces = np.asarray(loaded.faces, dtype=np.int64)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise MeshError(f"{path}: a face refers to vertex {int(faces.max()) if faces.max() >= len(vertices) else int(faces.min())}, "
                        f"but the file has {len(vertices)} vertices; fix the face list")
    try:
        if len(faces) == 0:
            raise MeshError("the mesh has no faces")
        if not np.all(np.isfinite(vertices)):
            bad = int(np.count_nonzero(~np.all(np.isfinite(vertices), axis=1)))
            raise MeshError(f"{bad} vertex position(s) are NaN or infinite; fix or remove them")
        holes = stitched = 0
        capped = np.zeros(len(faces), dtype=bool)
        mesh = SurfaceMesh(vertices, faces)
        if mesh.boundary_edge_count:
            if not repair:
                raise MeshError(
                    f"the mesh is not watertight: {mesh.boundary_edge_count} boundary edges in "
                    f"{len(boundary_loops(faces))} hole(s); close it, or pass --repair to cap the holes with flat fans"
                )
            vertices, faces, stitched = stitch_seams(mesh, WELD_TOLERANCE * mesh.scale)
            vertices, faces, capped, holes = cap_holes(vertices, faces)
            mesh = SurfaceMesh(vertices, faces)
            if mesh.boundary_edge_count:
                raise MeshError(f"--repair could not close every hole ({mesh.boundary_edge_count} boundary edges remain)")
        wrong = mis_wound_faces(mesh.faces)
        if len(wrong):
            raise MeshError(f"{len(wrong)} face(s) are wound against their neighbours (first: face {int(wrong[0])}, "
                            "vertices " + " ".join(str(int(i)) for i in mesh.faces[wrong[0]]) + "); orient the faces "
                            "consistently (every edge used once in each direction), e.g. with your modeller's 'recalculate normals'")
        enclosed = signed_volume(mesh.vertices, mesh.faces)
        if not abs(enclosed) > 1e-9 * mesh.scale ** 3:
            raise MeshError(f"the mesh encloses no volume ({abs(enclosed):.3g} for a size of {mesh.scale:.3g}): it is flat or "
                            "folded onto itself; a crack needs a solid")
        flipped = False
        if enclosed < 0:
            mesh = SurfaceMesh(mesh.vertices, mesh.faces[:, ::-1])
            flipped = True
    except MeshError as error:
        raise MeshError([f"{path}: {problem}" for problem in error.problems]) from None
    return LoadedMesh(mesh, flipped, capped, holes, stitched)


def check_output_path(path: Path) -> Path:
    """The output path, or a :class:`MeshError` naming the formats that can be written."""
    path = Path(path)
    if path.suffix.lower() not in WRITE_SUFFIXES:
        raise MeshError(f"-o {path}: cannot write {path.suffix!r}; use one of {', '.join(WRITE_SUFFIXES)}")
    if path.is_dir():
        raise MeshError(f"-o {path}: is a folder; give a file name such as {path / 'cracked.ply'}")
    problem = writable_problem(path.absolute().parent)  # the folder is made when the file is written
    if problem:
        raise MeshError(f"-o {path}: {problem}; choose another folder")
    return path


def ply_bytes(vertices: np.ndarray, faces: np.ndarray, crack: np.ndarray | None = None) -> bytes:
    """Binary little-endian PLY: double vertices, int faces, optional per-face ``uchar crack``."""
    header = [
        "ply", "format binary_little_endian 1.0", "comment written by crackle",
        f"element vertex {len(vertices)}", "property double x", "property double y", "property double z",
        f"element face {len(faces)}", "property list uchar int vertex_indices",
    ]
    if crack is not None:
        header.append("property uchar crack")
    header.append("end_header")
    fields = [("n", "u1"), ("v", "<i4", (3,))] + ([("crack", "u1")] if crack is not None else [])
    records = np.zeros(len(faces), dtype=np.dtype(fields))
    records["n"] = 3
    records["v"] = faces
    if crack is not None:
        records["crack"] = crack.astype(np.uint8)
    return ("\n".join(header) + "\n").encode("ascii") + np.asarray(vertices, dtype="<f8").tobytes() + records.tobytes()


def obj_bytes(vertices: np.ndarray, faces: np.ndarray, crack: np.ndarray | None = None) -> bytes:
    """Wavefront OBJ with groups ``surface`` and ``crack`` (1-based indices)."""
    out = io.StringIO()
    out.write("# written by crackle\n")
    np.savetxt(out, vertices, fmt="v %.17g %.17g %.17g")
    groups = [("surface", np.ones(len(faces), bool))] if crack is None else [("surface", ~crack), ("crack", crack)]
    for name, mask in groups:
        if mask.any():
            out.write(f"g {name}\nusemtl {name}\n")
            np.savetxt(out, faces[mask] + 1, fmt="f %d %d %d")
    return out.getvalue().encode("ascii")


def glb_bytes(vertices: np.ndarray, faces: np.ndarray, crack: np.ndarray | None = None) -> bytes:
    """Binary glTF with one mesh per provenance (``surface``, ``crack``)."""
    import trimesh

    scene = trimesh.Scene()
    groups = [("surface", np.ones(len(faces), bool))] if crack is None else [("surface", ~crack), ("crack", crack)]
    for name, mask in groups:
        if mask.any():
            scene.add_geometry(trimesh.Trimesh(vertices, faces[mask], process=False), geom_name=name, node_name=name)
    return trimesh.exchange.gltf.export_glb(scene)


def write_mesh(path: Path, vertices: np.ndarray, faces: np.ndarray, crack: np.ndarray | None = None) -> Path:
    """Write a mesh atomically in the format its suffix names (see :data:`WRITE_SUFFIXES`)."""
    path = check_output_path(path)
    writer = {".ply": ply_bytes, ".obj": obj_bytes, ".glb": glb_bytes}[path.suffix.lower()]
    write_atomically(path, writer(vertices, faces, crack))
    return path
