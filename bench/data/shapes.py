"""Varied procedural families: several kinds of car, chair and aeroplane per category.

``realism.shapes = "varied"`` makes a category's models here instead of procedural.py's
one family each. A model id picks its kind (a saloon or a van, a stool or a bench) and
that kind's proportions, so the categories hold shapes as unlike one another as a real
collection's; ``realism.kinds`` narrows the kinds a category draws from. The object
frame is procedural.py's: +z up, +y the front.
"""

from __future__ import annotations

import numpy as np
import trimesh

from bench.data.procedural import DARK_GLASS, TYRE, _box, _colour, _cylinder, _merge, _paint, _rng
from bench.data.realism import VARIED_KINDS

CAR_KINDS, CHAIR_KINDS, AEROPLANE_KINDS = (VARIED_KINDS[c] for c in ("car", "chair", "aeroplane"))


def _prism(y_bottom, y_top, width, z0, z1, colour, width_top=None) -> trimesh.Trimesh:
    """A solid with a rectangular base spanning ``y_bottom`` (back, front) at height
    ``z0`` and a top spanning ``y_top`` at ``z1``: a cabin with raked screens."""
    width_top = width if width_top is None else width_top
    points = [(sx * w / 2, y, z) for (y0, y1), w, z in ((y_bottom, width, z0),
                                                        (y_top, width_top, z1))
              for y in (y0, y1) for sx in (1, -1)]
    return _paint(trimesh.convex.convex_hull(np.array(points)), colour)


def _draw_kind(family: str, model_id: int, kinds: tuple) -> tuple[np.random.Generator, str]:
    """A model's stream and its kind, the stream's first draw, so that narrowing the kinds
    changes no later draw of a model that keeps its kind."""
    rng = _rng(model_id, family)
    return rng, kinds[int(rng.integers(len(kinds)))]


def kind_of(family: str, model_id: int, kinds: tuple) -> str:
    """The kind ``family`` makes model ``model_id`` of, drawing from ``kinds``."""
    return _draw_kind(family, model_id, kinds)[1]


# --- cars -------------------------------------------------------------------------------

# kind: (length, width, body height, ground, cabin start and end as fractions of the
# length from the back, cabin height, rear rake, wheel radius), each a (low, high) range
_CAR = {
    "saloon": ((4.3, 5.0), (1.7, 1.9), (0.5, 0.65), (0.25, 0.32), (0.22, 0.3), (0.68, 0.74),
               (0.45, 0.6), (0.2, 0.35), (0.3, 0.36)),
    "hatchback": ((3.6, 4.2), (1.6, 1.8), (0.5, 0.65), (0.25, 0.32), (0.02, 0.06),
                  (0.62, 0.7), (0.5, 0.62), (0.15, 0.3), (0.28, 0.34)),
    "estate": ((4.5, 5.0), (1.7, 1.9), (0.5, 0.65), (0.25, 0.32), (0.02, 0.05), (0.66, 0.72),
               (0.5, 0.6), (0.0, 0.08), (0.3, 0.36)),
    "suv": ((4.3, 5.0), (1.8, 2.0), (0.7, 0.9), (0.38, 0.5), (0.03, 0.08), (0.68, 0.75),
            (0.6, 0.75), (0.0, 0.1), (0.38, 0.46)),
    "pickup": ((4.8, 5.6), (1.8, 2.0), (0.6, 0.8), (0.35, 0.48), (0.42, 0.5), (0.7, 0.76),
               (0.6, 0.75), (0.0, 0.06), (0.38, 0.45)),
    "van": ((4.6, 5.4), (1.8, 2.0), (0.7, 0.9), (0.3, 0.4), (0.0, 0.02), (0.8, 0.86),
            (1.0, 1.3), (0.0, 0.04), (0.32, 0.38)),
    "coupe": ((4.0, 4.6), (1.7, 1.9), (0.42, 0.52), (0.2, 0.26), (0.25, 0.33), (0.62, 0.68),
              (0.35, 0.45), (0.4, 0.6), (0.3, 0.36)),
}


def car_varied(model_id: int, kinds: tuple = CAR_KINDS) -> trimesh.Trimesh:
    rng, kind = _draw_kind("car_varied", model_id, kinds)
    if kind == "shuttle":
        return _shuttle(rng)
    length, width, body_h, ground, start, end, cabin_h, rake, wheel_r = (
        rng.uniform(*r) for r in _CAR[kind])
    paint = _colour(rng)
    top = ground + body_h
    back, front = -length / 2 + start * length, -length / 2 + end * length
    # the windscreen leans back by a third of the cabin's height, the rear by `rake`
    parts = [_box((width, length, body_h), (0, 0, ground + body_h / 2), paint),
             _prism((back, front), (back + rake, front - cabin_h * 0.8), width * 0.92, top,
                    top + cabin_h, DARK_GLASS, width * 0.8),
             _prism((back + rake * 0.9, front - cabin_h * 0.75),
                    (back + rake, front - cabin_h * 0.8), width * 0.82, top + cabin_h * 0.9,
                    top + cabin_h + 0.04, paint)]
    if kind == "pickup":  # an open bed behind the cab: low side walls and a tailgate
        for x in (width / 2 - 0.05, -width / 2 + 0.05):
            parts.append(_box((0.1, back + length / 2, 0.35),
                              (x, (back - length / 2) / 2, top + 0.17), paint))
        parts.append(_box((width, 0.1, 0.35), (0, -length / 2 + 0.05, top + 0.17), paint))
    if kind == "suv" and rng.random() < 0.6:  # roof rails
        for x in (width * 0.35, -width * 0.35):
            parts.append(_box((0.06, (front - back) * 0.7, 0.06),
                              (x, (back + front) / 2, top + cabin_h + 0.08), (60, 60, 60)))
    if kind == "coupe" and rng.random() < 0.6:  # a rear wing
        parts.append(_box((width * 0.9, 0.3, 0.05), (0, -length / 2 + 0.2, top + 0.3), paint))
        parts.append(_box((0.06, 0.06, 0.3), (0, -length / 2 + 0.2, top + 0.15), paint))
    axle = length / 2 - wheel_r - rng.uniform(0.25, 0.55)
    hub = (200, 200, 200) if rng.random() < 0.5 else TYRE
    for y in (axle * rng.uniform(0.95, 1.0), -axle):
        for x in (width / 2, -width / 2):
            parts.append(_cylinder(wheel_r, 0.26, (x, y, wheel_r), "x", TYRE))
            parts.append(_cylinder(wheel_r * 0.55, 0.28, (x, y, wheel_r), "x", hub, 10))
    light_z = ground + body_h * 0.72
    for x in (width * 0.36, -width * 0.36):
        parts.append(_box((0.34, 0.05, 0.14), (x, length / 2 + 0.02, light_z), (250, 245, 200)))
        parts.append(_box((0.3, 0.05, 0.14), (x, -length / 2 - 0.02, light_z), (210, 20, 20)))
    parts.append(_box((width * 0.5, 0.05, body_h * 0.35),  # the grille
                      (0, length / 2 + 0.02, ground + body_h * 0.4), (35, 35, 35)))
    return _merge(parts)


def _shuttle(rng) -> trimesh.Trimesh:
    """A people mover with a cab at each end: the same screens, lamps and grille front and
    back, and the axles placed alike, so a half turn about the vertical maps it onto
    itself."""
    length, width = rng.uniform(4.4, 5.4), rng.uniform(1.8, 2.0)
    body_h, ground = rng.uniform(0.6, 0.8), rng.uniform(0.3, 0.38)
    cabin_h, rake, wheel_r = rng.uniform(0.8, 1.1), rng.uniform(0.2, 0.4), rng.uniform(0.3, 0.36)
    paint, lamp = _colour(rng), (250, 220, 150)
    top, end = ground + body_h, length / 2 - 0.1
    parts = [_box((width, length, body_h), (0, 0, ground + body_h / 2), paint),
             _prism((-end, end), (-end + rake, end - rake), width * 0.92, top, top + cabin_h,
                    DARK_GLASS, width * 0.85),
             _box((width * 0.86, (end - rake) * 2, 0.05), (0, 0, top + cabin_h + 0.02), paint)]
    axle = length / 2 - wheel_r - rng.uniform(0.3, 0.5)
    for y in (axle, -axle):
        for x in (width / 2, -width / 2):
            parts.append(_cylinder(wheel_r, 0.26, (x, y, wheel_r), "x", TYRE))
    for y in (length / 2 + 0.02, -length / 2 - 0.02):
        for x in (width * 0.36, -width * 0.36):
            parts.append(_box((0.32, 0.05, 0.14), (x, y, ground + body_h * 0.72), lamp))
        parts.append(_box((width * 0.5, 0.05, body_h * 0.35),
                          (0, y, ground + body_h * 0.4), (35, 35, 35)))
    return _merge(parts)


# --- chairs -----------------------------------------------------------------------------

def chair_varied(model_id: int, kinds: tuple = CHAIR_KINDS) -> trimesh.Trimesh:
    rng, kind = _draw_kind("chair_varied", model_id, kinds)
    frame, cushion = _colour(rng), _colour(rng)
    seat_w = rng.uniform(2.4, 3.6) if kind == "bench" else rng.uniform(0.8, 1.2)
    seat_d = rng.uniform(0.7, 1.1)
    seat_h = rng.uniform(1.2, 1.6) if kind == "stool" and rng.random() < 0.5 \
        else rng.uniform(0.8, 1.1)
    seat_t, leg_t = rng.uniform(0.08, 0.2), rng.uniform(0.06, 0.12)
    parts = []
    if kind == "stool" and rng.random() < 0.5:
        parts.append(_cylinder(seat_w / 2, seat_t, (0, 0, seat_h), "z", cushion, 20))
    else:
        parts.append(_box((seat_w, seat_d, seat_t), (0, 0, seat_h), cushion))
    if kind == "office":
        parts += _star_base(rng, seat_h, seat_w, leg_t, frame)
    else:
        parts += _legs(rng, kind, seat_w, seat_d, seat_h, leg_t, frame)
    has_back = kind != "stool" and not (kind == "bench" and rng.random() < 0.4)
    if has_back:
        parts.append(_backrest(rng, kind, seat_w, seat_d, seat_h, seat_t,
                               frame if rng.random() < 0.5 else cushion))
    if kind in ("armchair", "office") or (kind == "bench" and rng.random() < 0.3):
        arm_h = rng.uniform(0.25, 0.4)
        solid = kind == "armchair" and rng.random() < 0.5
        for x in (seat_w / 2, -seat_w / 2):
            if solid:  # upholstered sides down to the floor
                parts.append(_box((0.12, seat_d, seat_h + arm_h), (x, 0, (seat_h + arm_h) / 2),
                                  cushion))
            else:
                parts.append(_box((0.08, seat_d * 0.8, 0.08), (x, 0, seat_h + arm_h), frame))
                parts.append(_box((0.06, 0.06, arm_h), (x, seat_d * 0.3, seat_h + arm_h / 2),
                                  frame))
    return _merge(parts)


def _legs(rng, kind, seat_w, seat_d, seat_h, leg_t, colour) -> list:
    if kind == "stool" and rng.random() < 0.4:
        count, splay = 3, rng.uniform(0.0, 0.15)
        parts = []
        for i in range(count):
            angle = 2 * np.pi * i / count
            leg = trimesh.creation.box(extents=(leg_t, leg_t, seat_h))
            leg.apply_transform(trimesh.transformations.rotation_matrix(splay, [1, 0, 0]))
            leg.apply_translation((0, seat_w * 0.32, seat_h / 2))
            leg.apply_transform(trimesh.transformations.rotation_matrix(angle, [0, 0, 1]))
            parts.append(_paint(leg, colour))
        return parts
    pairs = 3 if kind == "bench" and seat_w > 3.0 else 2
    parts = [_box((leg_t, leg_t, seat_h), (x, y, seat_h / 2), colour)
             for x in np.linspace(seat_w / 2 - leg_t, -seat_w / 2 + leg_t, pairs)
             for y in (seat_d / 2 - leg_t, -seat_d / 2 + leg_t)]
    if rng.random() < 0.4:  # stretchers between the legs
        height = seat_h * rng.uniform(0.2, 0.4)
        for y in (seat_d / 2 - leg_t, -seat_d / 2 + leg_t):
            parts.append(_box((seat_w - 2 * leg_t, leg_t * 0.6, leg_t * 0.6), (0, y, height),
                              colour))
    return parts


def _star_base(rng, seat_h, seat_w, leg_t, colour) -> list:
    """An office chair's column on a five-spoke star with casters."""
    parts = [_cylinder(leg_t * 0.7, seat_h, (0, 0, seat_h / 2), "z", colour, 10)]
    spokes, reach = int(rng.choice([4, 5, 5])), seat_w * rng.uniform(0.5, 0.65)
    for i in range(spokes):
        angle = 2 * np.pi * (i + 0.5) / spokes
        spoke = trimesh.creation.box(extents=(leg_t, reach, leg_t))
        spoke.apply_translation((0, reach / 2, leg_t * 1.5))
        caster = trimesh.creation.icosphere(subdivisions=1, radius=leg_t * 0.8)
        caster.apply_translation((0, reach, leg_t * 0.8))
        for piece in (spoke, caster):
            piece.apply_transform(trimesh.transformations.rotation_matrix(angle, [0, 0, 1]))
            parts.append(_paint(piece, TYRE if piece is caster else colour))
    return parts


def _backrest(rng, kind, seat_w, seat_d, seat_h, seat_t, colour) -> trimesh.Trimesh:
    back_h = rng.uniform(0.5, 0.8) if kind == "bench" else rng.uniform(0.6, 1.3)
    width = seat_w * (rng.uniform(0.7, 0.95) if kind == "office" else 1.0)
    back = trimesh.creation.box(extents=(width, 0.08, back_h))
    back.apply_transform(trimesh.transformations.rotation_matrix(-rng.uniform(0.0, 0.25),
                                                                 [1, 0, 0]))
    back.apply_translation((0, -seat_d / 2 + 0.04, seat_h + back_h / 2 + seat_t / 2))
    return _paint(back, colour)


# --- aeroplanes -------------------------------------------------------------------------

# kind: (length, radius, span, root chord, sweep, dihedral in degrees, tip chord ratio)
_PLANE = {
    "airliner": ((6.0, 8.0), (0.35, 0.5), (6.0, 8.0), (1.0, 1.5), (0.8, 1.4), (3, 7),
                 (0.3, 0.45)),
    "propeller": ((4.0, 5.0), (0.3, 0.4), (5.5, 7.0), (0.7, 0.9), (0.0, 0.1), (0, 5),
                  (0.7, 1.0)),
    "fighter": ((5.0, 6.5), (0.3, 0.42), (3.2, 4.5), (1.8, 2.6), (1.2, 2.0), (-4, 2),
                (0.1, 0.3)),
    "glider": ((4.0, 5.0), (0.2, 0.28), (10.0, 13.0), (0.5, 0.7), (0.0, 0.1), (2, 6),
               (0.4, 0.6)),
}


def aeroplane_varied(model_id: int, kinds: tuple = AEROPLANE_KINDS) -> trimesh.Trimesh:
    rng, kind = _draw_kind("aeroplane_varied", model_id, kinds)
    if kind == "tandem":
        return _tandem(rng)
    length, radius, span, chord, sweep, dihedral, taper = (rng.uniform(*r)
                                                           for r in _PLANE[kind])
    hull, trim = _colour(rng), _colour(rng)
    parts = [_cylinder(radius, length, (0, 0, 0), "y", hull)]
    nose = trimesh.creation.cone(radius=radius, height=radius * (4.0 if kind == "fighter"
                                                                 else rng.uniform(1.2, 2.5)),
                                 sections=16)
    nose.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    nose.apply_translation((0, length / 2, 0))
    parts.append(_paint(nose, hull))
    tail = trimesh.creation.cone(radius=radius, height=radius * 2.5, sections=16)
    tail.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    tail.apply_translation((0, -length / 2, 0))
    parts.append(_paint(tail, hull))
    parts.append(_box((radius * 1.1, length * (0.15 if kind in ("fighter", "glider") else 0.07),
                       radius * 0.5), (0, length * 0.36, radius * 0.75), DARK_GLASS))
    high_wing = kind == "propeller" and rng.random() < 0.5
    wing_y = length * (0.12 if kind == "propeller" else rng.uniform(-0.05, 0.08))
    wing_z = radius * (0.9 if high_wing else rng.choice([-0.6, -0.3]))
    for side in (1, -1):
        parts.append(_wing(side, span / 2, chord, chord * taper, sweep, dihedral,
                           (0, wing_y, wing_z), trim))
    if kind == "airliner":
        pairs = 1 if rng.random() < 0.7 else 2
        for side in (1, -1):
            for k in range(pairs):
                x = side * span * (0.17 + 0.14 * k)
                parts.append(_cylinder(radius * 0.45, chord * 0.9,
                                       (x, wing_y + chord * 0.5 - sweep * abs(x) / span * 2,
                                        wing_z - radius * 0.6), "y", (120, 120, 120), 12))
    if kind == "propeller":
        parts.append(_cylinder(span * 0.07, 0.05, (0, length / 2 + radius * 1.3, 0), "y",
                               (70, 70, 70), 12))  # the propeller disc
        for x in (0.7, -0.7):  # fixed landing gear
            parts.append(_cylinder(0.18, 0.1, (x * radius * 2, wing_y, -radius - 0.5), "x",
                                   TYRE, 10))
    parts += _tail(rng, kind, length, radius, trim)
    return _merge(parts)


def _tandem(rng) -> trimesh.Trimesh:
    """A tandem-wing aircraft alike at both ends: one fuselage with the same cone at each
    end, two equal straight wings placed alike fore and aft and a fin amidships, so a half
    turn about the vertical maps it onto itself."""
    length, radius = rng.uniform(4.0, 5.5), rng.uniform(0.28, 0.4)
    span, chord, dihedral = rng.uniform(4.0, 6.0), rng.uniform(0.6, 0.9), rng.uniform(0, 6)
    hull, trim = _colour(rng), _colour(rng)
    parts = [_cylinder(radius, length, (0, 0, 0), "y", hull),
             _box((radius * 1.1, length * 0.2, radius * 0.5), (0, 0, radius * 0.75),
                  DARK_GLASS),
             _box((0.08, length * 0.25, rng.uniform(0.7, 1.2)), (0, 0, radius * 1.2), trim)]
    for turn in (-np.pi / 2, np.pi / 2):
        cone = trimesh.creation.cone(radius=radius, height=radius * 2.0, sections=16)
        cone.apply_transform(trimesh.transformations.rotation_matrix(turn, [1, 0, 0]))
        cone.apply_translation((0, length / 2 * (1 if turn < 0 else -1), 0))
        parts.append(_paint(cone, hull))
    for y in (length * 0.3, -length * 0.3):
        for side in (1, -1):
            parts.append(_wing(side, span / 2, chord, chord, 0.0, dihedral,
                               (0, y, -radius * 0.3), trim))
    return _merge(parts)


def _wing(side, half_span, root, tip, sweep, dihedral_deg, at, colour) -> trimesh.Trimesh:
    """One wing: a tapered, swept plate rising at the dihedral angle, its root at ``at``."""
    lift = np.tan(np.deg2rad(dihedral_deg)) * half_span
    x0, y0, z0 = at
    points = [(x0, y0 + root / 2, z0), (x0, y0 - root / 2, z0),
              (x0 + side * half_span, y0 - sweep + tip / 2, z0 + lift),
              (x0 + side * half_span, y0 - sweep - tip / 2, z0 + lift)]
    points += [(x, y, z + 0.08) for x, y, z in points]
    return _paint(trimesh.convex.convex_hull(np.array(points)), colour)


def _tail(rng, kind, length, radius, colour) -> list:
    tail_y = -length / 2 + 0.4
    fin_h = rng.uniform(0.9, 1.6) * (0.8 if kind == "fighter" else 1.0)
    twin = kind == "fighter" and rng.random() < 0.5
    t_tail = kind == "glider" or (kind == "airliner" and rng.random() < 0.3)
    parts = []
    for x in ((radius * 0.8, -radius * 0.8) if twin else (0.0,)):
        fin = _prism((tail_y - 0.5, tail_y + 0.6), (tail_y - 0.6, tail_y - 0.1), 0.08,
                     radius * 0.5, radius + fin_h, colour)
        if twin:
            fin.apply_translation((x, 0, 0))
        parts.append(fin)
    stab = rng.uniform(1.6, 2.8) * (0.8 if kind == "glider" else 1.0)
    stab_z = radius + fin_h - 0.05 if t_tail else radius * 0.2
    parts.append(_box((stab, 0.6, 0.07), (0, tail_y - (0.35 if t_tail else 0.1), stab_z),
                      colour))
    return parts
