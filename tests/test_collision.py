"""The one reach into trimesh's privates (``collision.embree_scene``) is checked, so that a
trimesh upgrade fails here, loudly, before it can change any grasp."""

from __future__ import annotations

import numpy as np
import trimesh

from da2_tasks.grasps.collision import (
    TRIMESH_VERSION,
    embree_scene,
    first_hits,
    ray_engine,
    segments_hit,
)


def _rays(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    origins = rng.uniform(-0.3, 0.3, size=(n, 3))
    directions = rng.normal(size=(n, 3))
    return origins, directions / np.linalg.norm(directions, axis=1, keepdims=True)


def test_trimesh_is_the_version_whose_private_scene_we_read():
    assert trimesh.__version__ == TRIMESH_VERSION, (
        f"trimesh {trimesh.__version__} is not {TRIMESH_VERSION}: re-check "
        "da2_tasks.grasps.collision.embree_scene against the public ray API, then update "
        "TRIMESH_VERSION"
    )


def test_the_private_scene_exists_and_gives_the_public_api_hits(rng):
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.2)
    engine = ray_engine(mesh)
    scene = embree_scene(engine)
    assert hasattr(scene, "run") and hasattr(scene, "scale")
    origins, directions = _rays(rng, 500)
    faces, locations = first_hits(engine, origins, directions)
    public = engine.intersects_first(origins, directions)  # trimesh's documented first hit
    np.testing.assert_array_equal(faces, public)
    hit = faces >= 0
    assert 0 < hit.sum() < len(hit)  # the rays both hit and miss: the comparison means something
    _, index, public_locations = engine.intersects_id(
        origins, directions, multiple_hits=False, return_locations=True
    )
    np.testing.assert_allclose(locations[index], public_locations, atol=1e-6)


def test_segments_hit_agrees_with_first_hit_distances(rng):
    mesh = trimesh.creation.box(extents=(0.3, 0.3, 0.3))
    engine = ray_engine(mesh)
    origins, directions = _rays(rng, 400)
    lengths = rng.uniform(0.01, 0.5, size=len(origins))
    faces, locations = first_hits(engine, origins, directions)
    distance = np.where(faces >= 0, np.linalg.norm(locations - origins, axis=1), np.inf)
    expected = distance <= lengths
    clear = np.abs(distance - lengths) > 1e-5  # away from the float32 boundary
    np.testing.assert_array_equal(
        segments_hit(engine, origins, directions, lengths)[clear], expected[clear]
    )
    assert expected.any() and (~expected).any()
