"""Reading, checking, repairing and writing triangle meshes.

Input meshes must be closed, consistently oriented 2-manifolds: the carving Boolean needs a
solid. A mesh that is inside out is turned the right way (and the caller is told); one with
holes is an error unless ``repair`` caps them with flat fans around each hole's centroid. Cracked
meshes are written with their face provenance: PLY gets a per-face ``crack`` property (1 on crack
walls), OBJ two groups (``surface`` and ``crack``), glTF two meshes of those names.
"""

from __future__ import annotations

import io
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.atomic import writable_problem, write_atomically
from pipeline.errors import MeshError
from pipeline.geometry.surface import SurfaceMesh, signed_volume
from pipeline.geometry.vectors import cross, lengths
from pipeline.geometry.weld import WELD_TOLERANCE, collapsed_faces, weld_labels
from pipeline.validation import read_input

READ_SUFFIXES = (".off", ".ply", ".obj", ".stl", ".glb", ".gltf")
WRITE_SUFFIXES = (".ply", ".obj", ".glb")
#: Largest mesh file read, and largest side file (an OBJ's materials, a glTF's buffers): a
#: 10-million-triangle binary PLY is 200 MiB. A bound on what a path naming a device, a sparse
#: file or a hostile header can make crackle read.
MAX_MESH_BYTES = 2**30
#: Text formats crackle decodes itself (UTF-8, else Latin-1, which every byte is): trimesh would
#: reach for the optional charset_normalizer on anything but UTF-8.
TEXT_SUFFIXES = (".off", ".obj")
#: Fewest bytes a vertex and a face take in a text OFF file (``0 0 0\n``, ``3 0 0 0\n``).
OFF_VERTEX_BYTES, OFF_FACE_BYTES = 6, 8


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
        return f"repair capped {self.holes} hole(s) with flat fans{stitched}"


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
                    for vertex in path[cut + 1 :]:
                        del where[vertex]
                    path = path[: cut + 1]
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
    capped[len(faces) :] = True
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


def claimed_size_problem(data: bytes, suffix: str) -> str | None:
    """Why a mesh file's header claims more than the file holds (None when it does not): checked
    before any reader allocates what a header says (an OFF header of two billion vertices made
    trimesh allocate 44.7 GiB). OFF: the fewest bytes its vertices and faces take as text; PLY:
    each element's fewest bytes (binary: its fixed properties' sizes; text: two bytes a value)."""
    if suffix == ".off":
        tokens = re.sub(rb"#[^\n]*", b" ", data[:4096]).split()
        if tokens and tokens[0].upper().endswith(b"OFF") and len(tokens) >= 3:
            head = tokens[1:3]
            try:
                vertices, faces = (int(t) for t in head)
            except ValueError:
                return None  # the reader says what is wrong
            if vertices < 0 or faces < 0:
                return f"its header claims {vertices} vertices and {faces} faces; counts cannot be negative"
            if vertices * OFF_VERTEX_BYTES + faces * OFF_FACE_BYTES > len(data):
                return (
                    f"its header claims {vertices:,} vertices and {faces:,} faces, more than its {len(data):,} bytes "
                    "can hold: the file is truncated or its header is wrong"
                )
        return None
    if suffix == ".ply" and data.startswith(b"ply"):
        end = data.find(b"end_header", 0, 1 << 20)
        if end < 0:
            return None
        sizes = {
            "char": 1,
            "uchar": 1,
            "int8": 1,
            "uint8": 1,
            "short": 2,
            "ushort": 2,
            "int16": 2,
            "uint16": 2,
            "int": 4,
            "uint": 4,
            "int32": 4,
            "uint32": 4,
            "float": 4,
            "float32": 4,
            "double": 8,
            "float64": 8,
        }
        binary, elements = True, []
        for line in data[:end].decode("latin-1").splitlines():
            words = line.split()
            if words[:1] == ["format"] and len(words) > 1:
                binary = words[1] != "ascii"
            elif words[:1] == ["element"] and len(words) == 3 and words[2].isdigit():
                elements.append([words[1], int(words[2]), 0])
            elif words[:1] == ["property"] and elements and len(words) >= 3:
                # A list takes its count at least; a plain property its size (text: a digit and a space).
                size = sizes.get(words[2], 1) if words[1] == "list" else sizes.get(words[1], 1)
                elements[-1][2] += size if binary else 2
        least = sum(count * max(row, 1) for _, count, row in elements)
        if least > len(data) - end:
            claims = ", ".join(f"{count:,} of element {name!r}" for name, count, _ in elements)
            return (
                f"its header claims {claims}, more than its {len(data):,} bytes can hold: the file is truncated or "
                "its header is wrong"
            )
    return None


def decoded_text(data: bytes) -> str:
    """A text mesh file's characters: UTF-8, else Latin-1 (a comment in another encoding must not
    stop a mesh from loading; the numbers are ASCII in every one)."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _bounded_resolver(folder: Path):
    """A trimesh resolver for an OBJ's materials and a glTF's buffers that reads only regular files,
    each at most :data:`MAX_MESH_BYTES` (a side file named ``/dev/zero`` would never end)."""
    from trimesh.resolvers import FilePathResolver

    class BoundedResolver(FilePathResolver):
        def get(self, name: str) -> bytes:
            path = Path(self.parent) / str(name).strip()
            try:
                return read_input(path, MAX_MESH_BYTES, f"file {name!r} the mesh names")
            except ValueError as error:
                raise MeshError(str(error)) from None

    return BoundedResolver(str(folder))


def weld_soup(vertices: np.ndarray, faces: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Corners within ``tolerance`` merged into one vertex (an STL stores every triangle's corners
    apart, as every STL reader welds before it looks at the topology): ``vertices (n', 3)``,
    ``faces (m, 3)``; faces that collapse are dropped."""
    labels = weld_labels(vertices, tolerance)
    if labels is None:
        return vertices, faces
    _, first = np.unique(labels, return_index=True)
    _, compact = np.unique(labels, return_inverse=True)
    welded = compact[faces]
    keep = ~collapsed_faces(welded)
    return vertices[first], welded[keep]


def shell_problems(mesh: SurfaceMesh) -> list[str]:
    """Why a closed, consistently wound mesh of several shells is not one solid (empty when it is):
    two shells that cross each other, a shell inside another wound the same way (it counts twice),
    or a shell wound inside out on its own. A cavity, a shell inside another wound inward, is a
    valid solid (a hollow object). The test: the winding number of the whole mesh is 0 or 1 just
    outside and just inside every shell, and no two shells' triangles cross."""
    from pipeline.geometry.solid_check import crossing_pairs, winding_numbers
    from pipeline.geometry.surface import face_components

    faces = mesh.faces
    face_shell = face_components(faces, len(mesh.vertices))
    shells = int(face_shell.max()) + 1
    if shells < 2:
        return []
    sizes = np.bincount(face_shell)
    problems = []
    report = crossing_pairs(mesh.vertices, faces, face_shell)
    for a, b in report.overlapping_parts()[:5]:
        problems.append(
            f"shells {a} and {b} (of {shells}; {sizes[a]:,} and {sizes[b]:,} faces) cross each other: the mesh "
            "is not one solid, and a carve of it would be wrong; unite them (a Boolean union in your modeller) "
            "or keep one"
        )
    # Each shell's largest face: a probe just off it on either side.
    corners = mesh.vertices[faces]
    normals = cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    areas = lengths(normals)
    order = np.lexsort((-areas, face_shell))
    largest = order[np.searchsorted(face_shell[order], np.arange(shells))]
    centres = corners[largest].mean(axis=1)
    steps = 1e-6 * mesh.scale * normals[largest] / np.maximum(areas[largest], 1e-300)[:, None]
    probes = np.stack([centres + steps, centres - steps], axis=1).reshape(-1, 3)
    winding = np.rint(winding_numbers(mesh.vertices, faces, probes)).astype(int).reshape(-1, 2)
    for shell, (outside, inside) in enumerate(winding):
        # Across a face against its normal the winding number rises by one, so only the levels say what is wrong.
        if min(outside, inside) < 0:
            problems.append(
                f"shell {shell} (of {shells}; {sizes[shell]:,} faces) is wound inside out, and lies inside no "
                "shell that would make it a cavity; turn its faces the right way"
            )
        elif max(outside, inside) > 1:
            problems.append(
                f"shell {shell} (of {shells}; {sizes[shell]:,} faces) lies inside another shell wound the same "
                "way, so the space inside it counts twice: wind it inward to make it a cavity (a hollow "
                "object), or remove it"
            )
    return problems


def read_triangle_off(path: Path, raw: bytes | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """A plain triangle OFF file read with numpy alone: ``vertices (n, 3)``, ``faces (m, 3)``.

    Returns None for anything else (polygons, colours, comments inside the data, a malformed
    file), which then goes to trimesh's general reader and its messages. trimesh's OFF reader
    splits every line in Python: 0.85 s of a 0.96 s bunny load (75k faces); numpy's C text
    parser (``loadtxt``) takes 0.05 s, half of splitting the text in Python and converting tokens.
    """
    if raw is None:
        try:
            raw = read_input(path, MAX_MESH_BYTES, "mesh")
        except ValueError:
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


def load_mesh(path: Path, repair: bool = False, repair_hint: str = "pass --repair") -> LoadedMesh:
    """Read and check a mesh file.

    Args:
        repair: close holes (stitch seams, cap the rest with flat fans).
        repair_hint: how the caller asks for ``repair`` (the not-watertight message says it): the
            command line's flag, or a scene's ``repair = true``.

    Raises:
        MeshError: unreadable or unknown format, NaN or infinite vertices, degenerate faces,
            non-manifold edges, or holes (without ``repair``); each message names the file.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in READ_SUFFIXES:
        raise MeshError(f"{path}: unknown mesh format {path.suffix!r}; use one of {', '.join(READ_SUFFIXES)}")
    try:
        os.lstat(path)
    except FileNotFoundError:
        raise MeshError(f"{path}: no such file") from None
    except OSError:
        pass  # a name too long and the like: the reader says what
    try:
        data = read_input(path, MAX_MESH_BYTES, "mesh")
    except ValueError as error:
        raise MeshError(f"{path}: {error}") from None
    claimed = claimed_size_problem(data, suffix)
    if claimed:
        raise MeshError(f"{path}: {claimed}")
    triangles = read_triangle_off(path, data) if suffix == ".off" else None
    if triangles is not None:
        vertices, faces = triangles
    else:
        import trimesh  # heavy (1.5 s to import): only the general reader needs it

        source = io.StringIO(decoded_text(data)) if suffix in TEXT_SUFFIXES else io.BytesIO(data)
        try:
            loaded = trimesh.load(
                source, file_type=suffix[1:], resolver=_bounded_resolver(path.parent), process=False, force="mesh"
            )
        except MeshError as error:
            raise MeshError([f"{path}: {problem}" for problem in error.problems]) from None
        except Exception as error:  # trimesh raises many types for broken files
            raise MeshError(f"{path}: cannot read the mesh as {suffix[1:].upper()}: {str(error)[:300]}") from None
        vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
        faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
        if suffix == ".stl" and len(faces) and np.all(np.isfinite(vertices)):
            size = float(np.linalg.norm(np.ptp(vertices, axis=0)))
            vertices, faces = weld_soup(vertices, faces, WELD_TOLERANCE * size)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise MeshError(
            f"{path}: a face refers to vertex "
            f"{int(faces.max()) if faces.max() >= len(vertices) else int(faces.min())}, "
            f"but the file has {len(vertices)} vertices; fix the face list"
        )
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
                    f"{len(boundary_loops(faces))} hole(s); close it, or {repair_hint} to cap the holes with flat fans"
                )
            vertices, faces, stitched = stitch_seams(mesh, WELD_TOLERANCE * mesh.scale)
            vertices, faces, capped, holes = cap_holes(vertices, faces)
            mesh = SurfaceMesh(vertices, faces)
            if mesh.boundary_edge_count:
                raise MeshError(f"repair could not close every hole ({mesh.boundary_edge_count} boundary edges remain)")
        wrong = mis_wound_faces(mesh.faces)
        if len(wrong):
            raise MeshError(
                f"{len(wrong)} face(s) are wound against their neighbours (first: face {int(wrong[0])}, "
                "vertices " + " ".join(str(int(i)) for i in mesh.faces[wrong[0]]) + "); orient the faces "
                "consistently (every edge used once in each direction), e.g. with your modeller's 'recalculate normals'"
            )
        enclosed = signed_volume(mesh.vertices, mesh.faces)
        if not abs(enclosed) > 1e-9 * mesh.scale**3:
            raise MeshError(
                f"the mesh encloses no volume ({abs(enclosed):.3g} for a size of {mesh.scale:.3g}): it is flat or "
                "folded onto itself; a crack needs a solid"
            )
        flipped = False
        if enclosed < 0:
            mesh = SurfaceMesh(mesh.vertices, mesh.faces[:, ::-1])
            flipped = True
        shells = shell_problems(mesh)
        if shells:
            raise MeshError(shells)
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
        "ply",
        "format binary_little_endian 1.0",
        "comment written by crackle",
        f"element vertex {len(vertices)}",
        "property double x",
        "property double y",
        "property double z",
        f"element face {len(faces)}",
        "property list uchar int vertex_indices",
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
