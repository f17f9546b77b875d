"""Procedural object families: each model id gives a deterministic, varied mesh.

Object frame: +z up, +y is the front (what a camera at azimuth 0 sees). Parts carry face
colours. Cars and planes are left-right mirror-symmetric like real ones; front and back
look alike at a glance but stay identifiable (bonnet vs boot, cockpit vs tail, backrest).
"""

from __future__ import annotations

import numpy as np
import trimesh

from bench.registry import Registry

DARK_GLASS = (40, 50, 70)
TYRE = (25, 25, 25)


def _rng(model_id: int, family: str) -> np.random.Generator:
    return np.random.default_rng([model_id, sum(map(ord, family))])


def _colour(rng: np.random.Generator) -> tuple[int, int, int]:
    hue = rng.uniform(0, 6)
    sector, frac = int(hue) % 6, hue % 1
    s, v = rng.uniform(0.5, 0.9), rng.uniform(0.55, 0.95)
    p, q, t = v * (1 - s), v * (1 - s * frac), v * (1 - s * (1 - frac))
    rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][sector]
    return tuple(int(255 * c) for c in rgb)


def _paint(mesh: trimesh.Trimesh, colour) -> trimesh.Trimesh:
    mesh.visual.face_colors = np.array([*colour, 255], dtype=np.uint8)
    return mesh


def _box(size, centre, colour) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=size)
    mesh.apply_translation(centre)
    return _paint(mesh, colour)


def _cylinder(radius, length, centre, axis, colour, sections=16) -> trimesh.Trimesh:
    mesh = trimesh.creation.cylinder(radius=radius, height=length, sections=sections)
    if axis == "x":
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    elif axis == "y":
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    mesh.apply_translation(centre)
    return _paint(mesh, colour)


def _merge(parts) -> trimesh.Trimesh:
    mesh = trimesh.util.concatenate(parts)
    return normalize(mesh)


def normalize(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Centre on the bounding-box centre and scale into the unit sphere."""
    mesh = mesh.copy()
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    radius = float(np.linalg.norm(mesh.vertices, axis=1).max())
    if radius > 0:
        mesh.apply_scale(1.0 / radius)
    return mesh


def car(model_id: int, symmetric: bool = False) -> trimesh.Trimesh:
    rng = _rng(model_id, "car_symmetric" if symmetric else "car")
    body_colour = _colour(rng)
    length, width = rng.uniform(3.6, 5.0), rng.uniform(1.6, 2.0)
    body_h, ground = rng.uniform(0.45, 0.7), rng.uniform(0.25, 0.4)
    cabin_len = length * rng.uniform(0.35, 0.55)
    cabin_h = rng.uniform(0.4, 0.65)
    # The cabin sits behind the middle (a longer bonnet than boot), as on most cars.
    cabin_y = 0.0 if symmetric else -length * rng.uniform(0.06, 0.16)
    parts = [
        _box((width, length, body_h), (0, 0, ground + body_h / 2), body_colour),
        _box((width * rng.uniform(0.8, 0.95), cabin_len, cabin_h),
             (0, cabin_y, ground + body_h + cabin_h / 2), DARK_GLASS),
        _box((width * 0.82, cabin_len * 0.8, 0.06),
             (0, cabin_y, ground + body_h + cabin_h + 0.03), body_colour),
    ]
    wheel_r = rng.uniform(0.3, 0.42)
    axle = length / 2 - wheel_r - rng.uniform(0.2, 0.45)
    for y in (axle, -axle):
        for x in (width / 2, -width / 2):
            parts.append(_cylinder(wheel_r, 0.25, (x, y, wheel_r), "x", TYRE))
    front_light = (250, 245, 200)
    rear_light = front_light if symmetric else (220, 20, 20)
    light_z = ground + body_h * 0.7
    for x in (width * 0.35, -width * 0.35):
        parts.append(_box((0.35, 0.05, 0.15), (x, length / 2 + 0.02, light_z), front_light))
        parts.append(_box((0.35, 0.05, 0.15), (x, -length / 2 - 0.02, light_z), rear_light))
    if not symmetric and rng.random() < 0.5:  # a spoiler on some cars marks the rear
        parts.append(_box((width * 0.9, 0.25, 0.06), (0, -length / 2 + 0.15,
                                                        ground + body_h + 0.25), body_colour))
    return _merge(parts)


def car_symmetric(model_id: int) -> trimesh.Trimesh:
    return car(model_id, symmetric=True)


def aeroplane(model_id: int) -> trimesh.Trimesh:
    rng = _rng(model_id, "aeroplane")
    hull_colour, trim_colour = _colour(rng), _colour(rng)
    length, radius = rng.uniform(5.0, 8.0), rng.uniform(0.3, 0.5)
    parts = [_cylinder(radius, length, (0, 0, 0), "y", hull_colour)]
    nose = trimesh.creation.cone(radius=radius, height=radius * rng.uniform(1.5, 3.0),
                                 sections=16)
    nose.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    nose.apply_translation((0, length / 2, 0))
    parts.append(_paint(nose, hull_colour))
    parts.append(_box((radius * 1.2, length * 0.08, radius * 0.5),
                      (0, length / 2 - length * 0.06, radius * 0.8), DARK_GLASS))
    span, chord = rng.uniform(6.0, 10.0), rng.uniform(0.8, 1.5)
    sweep = rng.uniform(0.0, 0.7)  # how far the wing tips sit behind the root
    wing_y = length * rng.uniform(-0.05, 0.15)
    wing_z = rng.choice([-0.6, 0.0, 0.6]) * radius
    for side in (1, -1):
        wing = trimesh.creation.box(extents=(span / 2, chord, 0.1))
        tip_offset = sweep * chord * 2
        shear = np.eye(4)
        shear[1, 0] = -side * tip_offset / (span / 2)  # tips swept back, roots at wing_y
        wing.apply_transform(shear)
        wing.apply_translation((side * span / 4, wing_y - tip_offset / 2, wing_z))
        parts.append(_paint(wing, trim_colour))
        if rng.random() < 0.6 or model_id % 3 == 0:
            parts.append(_cylinder(radius * 0.4, chord * 1.1,
                                   (side * span * 0.2, wing_y, wing_z - radius * 0.6),
                                   "y", (90, 90, 90), sections=10))
    tail_y = -length / 2 + 0.5
    fin_h = rng.uniform(1.0, 1.8)
    parts.append(_box((0.1, 1.0, fin_h), (0, tail_y, radius + fin_h / 2 - 0.1), trim_colour))
    stab = rng.uniform(1.8, 3.2)
    stab_z = rng.choice([0.0, fin_h * 0.9])  # conventional or T-tail
    parts.append(_box((stab, 0.7, 0.08), (0, tail_y, stab_z + radius * 0.3), trim_colour))
    return _merge(parts)


def chair(model_id: int) -> trimesh.Trimesh:
    rng = _rng(model_id, "chair")
    wood, cushion = _colour(rng), _colour(rng)
    seat_w, seat_d = rng.uniform(0.8, 1.2), rng.uniform(0.8, 1.1)
    seat_h, seat_t = rng.uniform(0.8, 1.1), rng.uniform(0.08, 0.18)
    leg_t = rng.uniform(0.06, 0.12)
    parts = [_box((seat_w, seat_d, seat_t), (0, 0, seat_h), cushion)]
    back_h = rng.uniform(0.6, 1.2)
    back_tilt = rng.uniform(0.0, 0.15)
    back = trimesh.creation.box(extents=(seat_w, 0.08, back_h))
    back.apply_transform(trimesh.transformations.rotation_matrix(-back_tilt, [1, 0, 0]))
    back.apply_translation((0, -seat_d / 2 + 0.04, seat_h + back_h / 2 + seat_t / 2))
    parts.append(_paint(back, wood if rng.random() < 0.5 else cushion))
    legs = int(rng.choice([3, 4, 4, 4, 5]))
    if legs == 4:
        for x in (seat_w / 2 - leg_t, -seat_w / 2 + leg_t):
            for y in (seat_d / 2 - leg_t, -seat_d / 2 + leg_t):
                parts.append(_box((leg_t, leg_t, seat_h), (x, y, seat_h / 2), wood))
    else:  # a pedestal with `legs` feet, as on office chairs
        parts.append(_cylinder(leg_t * 0.7, seat_h, (0, 0, seat_h / 2), "z", wood, 10))
        for i in range(legs):
            angle = 2 * np.pi * i / legs
            foot = trimesh.creation.box(extents=(leg_t, seat_w * 0.55, leg_t))
            foot.apply_translation((0, seat_w * 0.27, leg_t / 2))
            foot.apply_transform(trimesh.transformations.rotation_matrix(angle, [0, 0, 1]))
            parts.append(_paint(foot, wood))
    if rng.random() < 0.4:
        arm_h = rng.uniform(0.25, 0.4)
        for x in (seat_w / 2, -seat_w / 2):
            parts.append(_box((0.08, seat_d * 0.8, 0.08), (x, 0, seat_h + arm_h), wood))
            parts.append(_box((0.06, 0.06, arm_h), (x, seat_d * 0.3, seat_h + arm_h / 2), wood))
    return _merge(parts)


OCTAHEDRON_COLOURS = [(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200),
                      (245, 130, 48), (145, 30, 180), (70, 240, 240), (240, 50, 230)]


def octahedron(model_id: int = 0) -> trimesh.Trimesh:
    """The same octahedron for every model id; one colour per face."""
    mesh = trimesh.Trimesh(*_octahedron_geometry(), process=False)
    mesh.visual.face_colors = np.array([[*c, 255] for c in OCTAHEDRON_COLOURS], np.uint8)
    return normalize(mesh)


def _octahedron_geometry():
    vertices = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
                        dtype=np.float64)
    faces = []
    for x in (0, 1):
        for y in (2, 3):
            for z in (4, 5):
                face = [x, y, z]
                normal = vertices[x] + vertices[y] + vertices[z]
                a, b, c = vertices[face]
                if np.dot(np.cross(b - a, c - a), normal) < 0:
                    face = [x, z, y]
                faces.append(face)
    return vertices, np.array(faces)


FAMILIES = Registry("dataset family")
FAMILIES.add("aeroplane", "bench.data.procedural:aeroplane",
             "procedural aeroplanes: fuselage, swept wings, tail, engines")
FAMILIES.add("car", "bench.data.procedural:car",
             "procedural cars: body, offset cabin, wheels, lights")
FAMILIES.add("chair", "bench.data.procedural:chair",
             "procedural chairs: seat, backrest, 3-5 legs, optional arms")
FAMILIES.add("car_symmetric", "bench.data.procedural:car_symmetric",
             "cars that are exactly front/back symmetric (degenerate-solution studies)")
FAMILIES.add("octahedron", "bench.data.procedural:octahedron",
             "one octahedron with a colour per face (unsupervised toy experiment)")
FAMILIES.add("car_varied", "bench.data.shapes:car_varied",
             "cars of seven kinds: saloon, hatchback, estate, SUV, pickup, van, coupé")
FAMILIES.add("chair_varied", "bench.data.shapes:chair_varied",
             "seats of five kinds: side chairs, armchairs, stools, office chairs, benches")
FAMILIES.add("aeroplane_varied", "bench.data.shapes:aeroplane_varied",
             "aircraft of four kinds: airliners, light propeller aircraft, fighters, gliders")
