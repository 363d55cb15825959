"""A tiny OBJ reader for the test shapes: ``v``, ``f`` (``a``, ``a/b``, ``a/b/c``, ``a//c``,
negative indices) and OpenSubdiv's ``t crease`` / ``t corner`` tag lines (0-based indices)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class ObjMesh:
    V: np.ndarray                    # (n, 3) float64
    offsets: np.ndarray              # (F + 1,) int64
    corners: np.ndarray              # (C,) int64
    creases: list = field(default_factory=list)   # [(v0, v1, sharpness)]
    corner_tags: list = field(default_factory=list)  # [(v, sharpness)]
    tags: dict = field(default_factory=dict)      # other ``t`` lines: name -> list of tokens


def read_obj(path):
    verts, faces, creases, corner_tags, tags = [], [], [], [], {}
    with open(path) as fh:
        for line in fh:
            tok = line.split()
            if not tok:
                continue
            if tok[0] == "v":
                verts.append([float(x) for x in tok[1:4]])
            elif tok[0] == "f":
                idx = [int(t.split("/")[0]) for t in tok[1:]]
                faces.append([i - 1 if i > 0 else len(verts) + i for i in idx])
            elif tok[0] == "t" and len(tok) >= 3:
                name = tok[1]
                counts = [int(c) for c in tok[2].split("/")]
                args = tok[3:]
                ints = [int(a) for a in args[:counts[0]]]
                floats = [float(a) for a in args[counts[0]:counts[0] + counts[1]]]
                if name == "crease":
                    # a crease tag may list a chain of vertices sharing one sharpness
                    s = floats[0] if floats else 10.0
                    for a, b in zip(ints[:-1], ints[1:]):
                        creases.append((a, b, s))
                elif name == "corner":
                    for i, v in enumerate(ints):
                        corner_tags.append((v, floats[i] if i < len(floats) else floats[-1]))
                else:
                    tags.setdefault(name, []).append(args)
    sizes = np.array([len(f) for f in faces], dtype=np.int64)
    offsets = np.zeros(len(faces) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    corners = np.array([i for f in faces for i in f], dtype=np.int64)
    return ObjMesh(np.array(verts, dtype=np.float64).reshape(-1, 3), offsets, corners,
                   creases, corner_tags, tags)


def write_obj(path, V, offsets, corners):
    """Write ``V`` (n, 3) and the faces ``corners[offsets[f]:offsets[f + 1]]`` (0-based) as OBJ,
    coordinates as Python's shortest round-trip repr."""
    with open(path, "w") as fh:
        for v in V:
            fh.write("v " + " ".join(repr(float(x)) for x in v) + "\n")
        for f in range(len(offsets) - 1):
            fh.write("f " + " ".join(str(i + 1) for i in corners[offsets[f]:offsets[f + 1]]) + "\n")
