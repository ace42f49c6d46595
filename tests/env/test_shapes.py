"""The shape catalogue (paper, Appendix table "Randomization of objects"): registry, normalisation, meshes."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from env import meshes as mh
from env import shapes
from env.catalog import PRIMITIVE_KINDS, bounds


def test_registry_matches_paper_order() -> None:
    assert len(shapes.PAPER_ORDER) == 50
    assert len(set(shapes.PAPER_ORDER)) == 50
    assert shapes.SHAPES == shapes.PAPER_ORDER
    assert set(shapes._BUILDERS) == set(shapes.PAPER_ORDER)


def test_unknown_shape_is_rejected() -> None:
    with pytest.raises(ValueError, match="unknown shape"):
        shapes.shape_parts("unicorn")


@pytest.mark.parametrize("name", shapes.PAPER_ORDER)
def test_shape_is_normalised(name: str) -> None:
    parts = shapes.shape_parts(name)
    lo, hi = bounds(parts)
    assert abs(float((hi - lo).max()) - 1.0) < 1e-6
    assert abs(float(lo[2])) < 1e-6
    assert abs(float(lo[0] + hi[0])) < 1e-6
    assert abs(float(lo[1] + hi[1])) < 1e-6


@pytest.mark.parametrize("name", shapes.PAPER_ORDER)
def test_parts_are_valid_and_few(name: str) -> None:
    parts = shapes.shape_parts(name)
    assert 1 <= len(parts) <= shapes.MAX_PARTS
    # at least one part carries the object's colour
    assert any(not p.accent for p in parts)
    for p in parts:
        assert p.kind in PRIMITIVE_KINDS + ("mesh",)
        if p.kind != "mesh":
            assert all(s > 0 for s in p.size)
            continue
        v = np.asarray(p.vertices, dtype=float)
        assert v.ndim == 2 and v.shape[1] == 3 and np.isfinite(v).all()
        assert len(v) <= shapes.MAX_MESH_VERTICES
        f = np.asarray(p.faces)
        assert f.ndim == 2 and f.shape[1] == 3
        assert f.min() >= 0 and f.max() < len(v)
        # every triangle has three distinct corners
        assert (f[:, 0] != f[:, 1]).all() and (f[:, 1] != f[:, 2]).all() and (f[:, 0] != f[:, 2]).all()


@pytest.mark.parametrize("name", shapes.PAPER_ORDER)
def test_meshes_are_closed_and_outward(name: str) -> None:
    # MuJoCo draws faces as given and computes inertia from their signed volume:
    # each directed edge must meet its reverse exactly once, and the volume be > 0
    for p in shapes.shape_parts(name):
        if p.kind != "mesh":
            continue
        edges = Counter((int(a), int(b)) for t in p.faces for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])))
        assert all(n == 1 and edges[(b, a)] == 1 for (a, b), n in edges.items())
        mesh = mh.Mesh(np.asarray(p.vertices), np.asarray(p.faces))
        assert mesh.volume() > 0


def test_average_part_count_is_low() -> None:
    counts = [len(shapes.shape_parts(n)) for n in shapes.PAPER_ORDER]
    assert sum(counts) / len(counts) <= 7


def test_no_two_shapes_alike() -> None:
    seen: dict[tuple, str] = {}
    for name in shapes.PAPER_ORDER:
        parts = shapes.shape_parts(name)
        lo, hi = bounds(parts)
        key = (
            tuple(np.round(hi - lo, 4)),
            tuple(sorted((p.kind, p.accent, len(p.vertices or ())) for p in parts)),
        )
        assert key not in seen, f"{name} looks like {seen[key]}"
        seen[key] = name


def test_mesh_generators_are_outward() -> None:
    for mesh in (
        mh.box((1, 2, 3)),
        mh.sphere(1.0),
        mh.cylinder(1.0, 0.0, 2.0),
        mh.frustum(1.0, 0.0, 0.0, 1.0),
        mh.dome(1.0),
        mh.wedge(2.0, 1.0, 1.0),
        mh.torus(2.0, 0.5),
        mh.extrude([(0, 0), (2, 0), (2, 1), (1, 0.4), (0, 1)], 0.5, "y"),
        mh.sheet(1.0, 1.0, 0.1, lambda x, y: 0.1 * np.sin(3 * x)),
        mh.box((1, 1, 1)).scaled(-1, 1, 1),
    ):
        assert mesh.volume() > 0
    # a unit cube and a cylinder of radius 1, height 2 (12-gon: area 3)
    assert mh.box((0.5, 0.5, 0.5)).volume() == pytest.approx(1.0)
    assert mh.cylinder(1.0, 0.0, 2.0).volume() == pytest.approx(6.0)


def test_non_simple_polygon_is_rejected() -> None:
    with pytest.raises(ValueError):
        mh.extrude([(0, 0), (1, 1), (1, 0), (0, 1)], 0.1, "z")
