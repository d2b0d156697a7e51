"""A procedural set of everyday objects, in categories modelled on OakInk's.

The paper's objects are OakInk's scanned meshes (the paper, Sec. V-A: 30+ categories),
which cannot be downloaded here. This module stands in for them: each category is a short recipe that
turns a few randomised real-world dimensions into a compound of primitives, and `make_object` (objects.py)
turns that into an object with its frame at the centre of mass, its mass, inertia and surface points.

Design:
  * A `Category` is data plus one build function: the intents it supports, with the part labels a grasp
    of that intent goes on ("mug": use -> handle, hold -> body), and its dimensions as named ranges in
    metres. An instance draws every dimension uniformly from its range; the build turns them into parts.
    Ranges are typical sizes of household items (our estimates, not measurements of OakInk's scans).
  * The simulator holds every object in one fixed template of geom slots (scene.NUM_BOX_SLOTS boxes and
    scene.NUM_CAPSULE_SLOTS capsules, a sphere being a capsule of zero length), so a recipe may use at
    most that many of each. Only boxes, capsules and spheres: MJX honours their sizes under vmap.
  * Objects are built in their natural resting pose (z up, resting on z = 0, long axis along x) because
    the env drops an object at the identity orientation in part of its resets (env.py,
    nominal_orientation_prob). Upright round things (bottles, mugs) get a flat square foot, inscribed in
    their circle, so that they stand instead of rocking on a capsule's round end.
  * Where a category has distinct functional parts, "use" goes on the part a person uses it by and
    "hand_over" on another one, so that the receiver can take the used part (a knife is handed over by
    its blade). This is our convention for OakInk's four intents, whose grasps we cannot look up.
  * Every sampled object is checked (`check_parts`): part kinds, slot counts, no primitive thinner than
    MIN_THICKNESS, and one connected rigid body (MuJoCo's exact geom-geom distances).
  * An instance is a pure function of (category, instance, seed): its generator is seeded from those
    three, with the category as a hash of its name, so adding a category leaves the others unchanged.

What these primitives cannot make: hollows (a cup or a bowl is solid), discs (a frying pan or a bowl is
square), loops (a handle is a V of two capsules, which leaves a hole for the fingers), tapers. Where
primitives overlap, MuJoCo counts their shared volume twice in the mass (objects.py); the env draws
the mass at every reset anyway (env.py, mass_range), so only the inertia's shape matters.
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Callable

import mujoco
import numpy as np

from assets import scene
from assets.dataset import INTENTS
from assets.objects import ObjectGeometry, Part, make_object

GENERATOR_VERSION = 1  # bump when a recipe or a range changes: a data set records the version it was built with
MIN_THICKNESS = 0.004  # m, the thinnest a primitive may be (diameter or box side): thinner ones chatter in contact
CONTACT_TOLERANCE = 0.001  # m, parts closer than this count as joined
IDENTITY = (1.0, 0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Category:
    """One object category: its grasp intents, its dimension ranges and the recipe that builds it."""

    name: str
    intents: dict[str, tuple[str, ...]]  # intent (of INTENTS) -> labels of the parts a grasp of it goes on
    dims: dict[str, tuple[float, float]]  # named dimension -> (min, max) in m, sampled uniformly
    build: Callable[[dict[str, float]], list[Part]]  # sampled dims -> parts (any frame)

    def __post_init__(self):
        unknown = set(self.intents) - set(INTENTS)
        if unknown or len(self.intents) < 2:
            raise ValueError(f"category {self.name}: intents {sorted(self.intents)} must be two or more of {INTENTS}")
        for dim, (lo, hi) in self.dims.items():
            if not 0 < lo <= hi:
                raise ValueError(f"category {self.name}: range of {dim} must satisfy 0 < min <= max, got {lo, hi}")


CATEGORIES: dict[str, Category] = {}


def _category(name: str, intents: dict[str, tuple[str, ...]], dims: dict[str, tuple[float, float]]):
    """Registers the decorated build function as category `name`."""

    def register(build):
        CATEGORIES[name] = Category(name, intents, dims, build)
        return build

    return register


# ---------------------------------------------------------------------------------------------------------
# SHAPE HELPERS


def _quat_axis_angle(axis, angle: float) -> tuple:
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, float), float(angle))
    return tuple(float(x) for x in q)


def _capsule(a, b, radius: float, label: str) -> Part:
    """A capsule whose end caps are centred at a and b (MuJoCo's fromto); it reaches `radius` beyond them."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    q = np.zeros(4)
    mujoco.mju_quatZ2Vec(q, b - a)  # the capsule's axis is its local z
    return Part("capsule", (float(radius), float(np.linalg.norm(b - a) / 2)), pos=tuple(float(x) for x in (a + b) / 2),
                quat=tuple(float(x) for x in q), label=label)


def _sphere(center, radius: float, label: str) -> Part:
    return Part("sphere", (float(radius),), pos=tuple(float(x) for x in center), label=label)


def _box(center, half, label: str, quat=IDENTITY) -> Part:
    return Part("box", tuple(float(x) for x in half), pos=tuple(float(x) for x in center), quat=tuple(quat),
                label=label)


def _box_span(lo, hi, label: str) -> Part:
    """An axis-aligned box from corner lo to corner hi."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return _box((lo + hi) / 2, (hi - lo) / 2, label)


def _upright(radius: float, height: float, label: str, z0: float = 0.0, foot: bool = True,
             flat_top: bool = False) -> list[Part]:
    """A standing round body from z0 to z0 + height: a vertical capsule on a square foot inscribed in its
    circle (so it stands flat and the foot never shows outside the round profile); `flat_top` adds the
    same square at the top, for open vessels (a cup's rim is flat, not a dome)."""
    assert height > 2 * radius, "a capsule is taller than it is wide (MuJoCo's compiler refuses zero length)"
    half = radius / np.sqrt(2)  # the inscribed square's half side
    parts = [_capsule((0, 0, z0 + radius), (0, 0, z0 + height - radius), radius, label)]
    if foot:
        parts.append(_box((0, 0, z0 + radius / 2), (half, half, radius / 2), label))
    if flat_top:
        parts.append(_box((0, 0, z0 + height - radius / 2), (half, half, radius / 2), label))
    return parts


def _v_handle(top, bottom, outer_x: float, radius: float, label: str = "handle") -> list[Part]:
    """A handle of two capsules from `top` and `bottom` (anchors inside the body) to an apex midway between
    them whose outer surface is at x = outer_x (outer_x < 0 builds it on the -x side)."""
    top, bottom = np.asarray(top, float), np.asarray(bottom, float)
    apex = (top + bottom) / 2
    apex[0] = outer_x - np.sign(outer_x) * radius
    return [_capsule(top, apex, radius, label), _capsule(apex, bottom, radius, label)]


# ---------------------------------------------------------------------------------------------------------
# CATEGORIES. Each recipe builds the object in its resting pose: z up, resting on z = 0, long axis along x.

# Vessels -------------------------------------------------------------------------------------------------


@_category("bottle", intents={"use": ("body",), "hold": ("body",), "lift_up": ("body", "neck"), "hand_over": ("neck",)},
           dims={"height": (0.20, 0.25), "diameter": (0.06, 0.08), "neck_length": (0.04, 0.07),
                 "neck_diameter": (0.022, 0.03)})
def _bottle(d):
    """A water or wine bottle: round body with domed shoulders, a narrow neck."""
    r, rn = d["diameter"] / 2, d["neck_diameter"] / 2
    body_h = d["height"] - d["neck_length"]
    return _upright(r, body_h, "body") + [_capsule((0, 0, body_h - r), (0, 0, d["height"] - rn), rn, "neck")]


@_category("cylinder_bottle",
           intents={"use": ("cap",), "hold": ("body",), "lift_up": ("body",), "hand_over": ("body",)},
           dims={"height": (0.11, 0.20), "diameter": (0.05, 0.07), "cap_height": (0.015, 0.03),
                 "cap_diameter": (0.035, 0.048)})
def _cylinder_bottle(d):
    """A can-like bottle (pill bottle, thermos) with a screw cap: "use" is opening it."""
    r, rc = d["diameter"] / 2, d["cap_diameter"] / 2
    body_h = d["height"] - d["cap_height"]
    # the cap's lower end cap sits inside the body's dome
    return _upright(r, body_h, "body") + [_capsule((0, 0, body_h - rc), (0, 0, d["height"] - rc), rc, "cap")]


@_category("mug", intents={"use": ("handle",), "hold": ("body",), "lift_up": ("body",), "hand_over": ("body",)},
           dims={"height": (0.09, 0.105), "diameter": (0.075, 0.088), "handle_reach": (0.025, 0.035),
                 "handle_diameter": (0.008, 0.012)})
def _mug(d):
    """A mug: flat-topped round body and a V handle on +x that leaves a hole for the fingers."""
    r, h = d["diameter"] / 2, d["height"]
    return _upright(r, h, "body", flat_top=True) + _v_handle(
        top=(0.8 * r, 0, 0.8 * h), bottom=(0.8 * r, 0, 0.25 * h), outer_x=r + d["handle_reach"],
        radius=d["handle_diameter"] / 2)


@_category("cup", intents={"use": ("body",), "hold": ("body",), "lift_up": ("body",), "hand_over": ("body",)},
           dims={"height": (0.088, 0.12), "diameter": (0.065, 0.082)})
def _cup(d):
    """A tumbler or paper cup: a flat-topped round body without a handle."""
    return _upright(d["diameter"] / 2, d["height"], "body", flat_top=True)


@_category("bowl", intents={"use": ("body",), "hold": ("body",), "lift_up": ("rim",), "hand_over": ("rim",)},
           dims={"width": (0.12, 0.16), "height": (0.045, 0.07), "foot_width": (0.06, 0.085),
                 "foot_height": (0.006, 0.01), "lip_diameter": (0.008, 0.012)})
def _bowl(d):
    """A square bowl on a foot, with a lip along two opposite rims that fingers can hook under."""
    w, h, fh, rl = d["width"], d["height"], d["foot_height"], d["lip_diameter"] / 2
    top = fh + h
    parts = [_box((0, 0, fh + h / 2), (w / 2, w / 2, h / 2), "body"),
             _box((0, 0, fh / 2), (d["foot_width"] / 2, d["foot_width"] / 2, fh / 2), "body")]
    for side in (-1, 1):  # the lip's axis lies a half radius outside the wall, at the rim's height
        x = side * (w / 2 + rl / 2)
        parts.append(_capsule((x, -w / 2 + rl, top - rl), (x, w / 2 - rl, top - rl), rl, "rim"))
    return parts


@_category("teapot", intents={"use": ("handle",), "hold": ("body",), "lift_up": ("handle",), "hand_over": ("body",)},
           dims={"diameter": (0.11, 0.15), "foot_height": (0.006, 0.01), "spout_length": (0.05, 0.07),
                 "spout_width": (0.012, 0.02), "handle_reach": (0.03, 0.04), "handle_diameter": (0.01, 0.014)})
def _teapot(d):
    """A round pot on a foot, a spout rising at 45 degrees on +x, a V handle on -x."""
    R = d["diameter"] / 2
    c = np.array([0.0, 0.0, R])
    spout_dir = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4)])
    spout_root = c + R * np.array([0.7, 0.0, -0.2])  # inside the pot, so the spout grows out of it
    spout_len = d["spout_length"] + 0.3 * R  # the part inside the pot plus the part that shows
    sw = d["spout_width"] / 2
    return [
        _sphere(c, R, "body"),
        _box((0, 0, d["foot_height"] / 2), (0.5 * R, 0.5 * R, d["foot_height"] / 2), "body"),
        # a box's local x rotated -45 degrees about y points up and forward
        _box(spout_root + spout_dir * spout_len / 2, (spout_len / 2, sw, sw), "spout",
             quat=_quat_axis_angle((0, 1, 0), -np.pi / 4)),
        *_v_handle(top=c + R * np.array([-0.75, 0, 0.45]), bottom=c + R * np.array([-0.75, 0, -0.35]),
                   outer_x=-R - d["handle_reach"], radius=d["handle_diameter"] / 2),
    ]


@_category("kettle", intents={"use": ("handle",), "hold": ("handle",), "lift_up": ("handle",), "hand_over": ("body",)},
           dims={"height": (0.20, 0.25), "diameter": (0.13, 0.16), "spout_length": (0.03, 0.05),
                 "spout_width": (0.015, 0.025), "handle_reach": (0.035, 0.045), "handle_diameter": (0.018, 0.025)})
def _kettle(d):
    """An electric kettle: tall round body, a short spout on +x, a long V handle on -x."""
    r, h = d["diameter"] / 2, d["height"]
    spout_dir = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4)])
    spout_root = np.array([0.7 * r, 0.0, h - r])  # on the rim of the dome's base, inside the body
    spout_len = d["spout_length"] + 0.3 * r
    sw = d["spout_width"] / 2
    # the anchors are at 0.75 r from the axis, inside both domes at these heights (their radius there >= 0.86 r)
    return _upright(r, h, "body") + [
        _box(spout_root + spout_dir * spout_len / 2, (spout_len / 2, sw, sw), "spout",
             quat=_quat_axis_angle((0, 1, 0), -np.pi / 4)),
        *_v_handle(top=(-0.75 * r, 0, h - 0.5 * r), bottom=(-0.75 * r, 0, 0.6 * r), outer_x=-r - d["handle_reach"],
                   radius=d["handle_diameter"] / 2),
    ]


@_category("wine_glass", intents={"use": ("stem",), "hold": ("bowl",), "lift_up": ("stem",), "hand_over": ("bowl",)},
           dims={"foot_width": (0.06, 0.075), "foot_thickness": (0.004, 0.006), "stem_length": (0.06, 0.09),
                 "stem_diameter": (0.006, 0.009), "bowl_diameter": (0.06, 0.08), "bowl_height": (0.085, 0.10)})
def _wine_glass(d):
    """A square foot, a thin stem, a round-bottomed bowl with a flat rim."""
    ft, rs = d["foot_thickness"], d["stem_diameter"] / 2
    stem_top = ft + d["stem_length"]
    fw = d["foot_width"] / 2
    return [_box((0, 0, ft / 2), (fw, fw, ft / 2), "foot"),
            _capsule((0, 0, ft / 2 + rs), (0, 0, stem_top), rs, "stem")] + _upright(  # its end in the foot
        d["bowl_diameter"] / 2, d["bowl_height"], "bowl", z0=stem_top - 0.002, foot=False, flat_top=True)


@_category("spray_bottle", intents={"use": ("trigger", "head"), "hold": ("body",), "lift_up": ("body",),
                                    "hand_over": ("body",)},
           dims={"body_height": (0.14, 0.19), "body_diameter": (0.055, 0.07), "head_length": (0.07, 0.09),
                 "head_width": (0.025, 0.035), "head_height": (0.03, 0.045), "trigger_length": (0.03, 0.045),
                 "trigger_diameter": (0.008, 0.012)})
def _spray_bottle(d):
    """A cleaning-spray bottle: a round body, a sprayer head reaching forward (+x), a trigger under it."""
    r, hb = d["body_diameter"] / 2, d["body_height"]
    head_lo = np.array([-0.5 * r, -d["head_width"] / 2, hb - 0.005])  # sunk into the body's dome
    head_hi = np.array([-0.5 * r + d["head_length"], d["head_width"] / 2, hb - 0.005 + d["head_height"]])
    x_trigger = (r + head_hi[0]) / 2  # between the body's front and the head's front
    return _upright(r, hb, "body") + [
        _box_span(head_lo, head_hi, "head"),
        _capsule((x_trigger, 0, head_lo[2]), (x_trigger, 0, head_lo[2] - d["trigger_length"]),
                 d["trigger_diameter"] / 2, "trigger"),
    ]


@_category("lotion_pump", intents={"use": ("pump",), "hold": ("body",), "lift_up": ("body",), "hand_over": ("body",)},
           dims={"body_height": (0.11, 0.17), "body_diameter": (0.05, 0.068), "neck_length": (0.02, 0.04),
                 "neck_diameter": (0.01, 0.015), "head_length": (0.04, 0.055), "head_width": (0.015, 0.02),
                 "head_height": (0.015, 0.02)})
def _lotion_pump(d):
    """A pump bottle: round body, a thin pump neck, a pump head with its nozzle towards +x."""
    hb, neck_top = d["body_height"], d["body_height"] + d["neck_length"]
    back = 0.012  # the head reaches this far behind the neck
    return _upright(d["body_diameter"] / 2, hb, "body") + [
        _capsule((0, 0, hb), (0, 0, neck_top), d["neck_diameter"] / 2, "pump"),
        _box_span((-back, -d["head_width"] / 2, neck_top), (d["head_length"] - back, d["head_width"] / 2,
                                                           neck_top + d["head_height"]), "pump"),
    ]


# Tools and utensils (thin and slender ones first: the paper's hardest, its Fig. 5) ---------------------------


@_category("knife", intents={"use": ("handle",), "hold": ("handle",), "lift_up": ("handle",), "hand_over": ("blade",)},
           dims={"blade_length": (0.09, 0.15), "blade_width": (0.018, 0.032), "blade_thickness": (0.004, 0.005),
                 "handle_length": (0.09, 0.12), "handle_diameter": (0.016, 0.024)})
def _knife(d):
    """A kitchen knife lying flat: round handle, flat blade on the handle's axis towards +x.
    Real blades are ~2 mm thick; this one is MIN_THICKNESS or a little more."""
    rh, lh, tang = d["handle_diameter"] / 2, d["handle_length"], 0.01  # the blade's tang runs 1 cm into the handle
    return [_capsule((rh, 0, rh), (lh - rh, 0, rh), rh, "handle"),
            _box_span((lh - tang, -d["blade_width"] / 2, rh - d["blade_thickness"] / 2),
                      (lh + d["blade_length"], d["blade_width"] / 2, rh + d["blade_thickness"] / 2), "blade")]


@_category("pen", intents={"use": ("grip",), "hold": ("barrel",), "lift_up": ("barrel",), "hand_over": ("barrel",)},
           dims={"length": (0.13, 0.15), "diameter": (0.008, 0.011), "grip_length": (0.03, 0.045),
                 "tip_length": (0.01, 0.016), "tip_diameter": (0.0045, 0.006)})
def _pen(d):
    """A ballpoint pen lying along x, its tip at +x: barrel, grip section, tip."""
    r, rt = d["diameter"] / 2, d["tip_diameter"] / 2
    body_end = d["length"] - d["tip_length"]  # where the barrel's round end meets the tip
    split = body_end - r - d["grip_length"]
    # barrel and grip share an end-cap centre, so they join without a seam
    return [_capsule((r, 0, r), (split, 0, r), r, "barrel"),
            _capsule((split, 0, r), (body_end - r, 0, r), r, "grip"),
            _capsule((body_end - r, 0, r), (d["length"] - rt, 0, r), rt, "tip")]


@_category("marker", intents={"use": ("barrel",), "hold": ("barrel",), "lift_up": ("barrel",), "hand_over": ("cap",)},
           dims={"length": (0.12, 0.14), "diameter": (0.014, 0.018), "cap_length": (0.04, 0.055),
                 "cap_diameter": (0.019, 0.023)})
def _marker(d):
    """A capped marker lying along x: barrel, and a thicker cap over its +x end."""
    rb, rc, length = d["diameter"] / 2, d["cap_diameter"] / 2, d["length"]
    cap_start = length - d["cap_length"]
    return [_capsule((rb, 0, rc), (cap_start + rc, 0, rc), rb, "barrel"),  # ends inside the cap
            _capsule((cap_start + rc, 0, rc), (length - rc, 0, rc), rc, "cap")]


@_category("toothbrush", intents={"use": ("handle",), "hold": ("handle",), "lift_up": ("handle",),
                                  "hand_over": ("neck", "head")},
           dims={"handle_length": (0.10, 0.12), "handle_diameter": (0.011, 0.015), "neck_length": (0.03, 0.045),
                 "neck_diameter": (0.006, 0.008), "head_length": (0.025, 0.032), "head_width": (0.01, 0.013),
                 "head_height": (0.012, 0.016)})
def _toothbrush(d):
    """A toothbrush lying along x: handle, thin neck, brush head (with its bristles) at +x, bristles up."""
    rh, rn = d["handle_diameter"] / 2, d["neck_diameter"] / 2
    neck_end = d["handle_length"] + d["neck_length"]
    head_bottom = rh - rn  # flush with the neck's underside
    return [_capsule((rh, 0, rh), (d["handle_length"] - rh, 0, rh), rh, "handle"),
            _capsule((d["handle_length"] - rh, 0, rh), (neck_end, 0, rh), rn, "neck"),
            _box_span((neck_end - 0.005, -d["head_width"] / 2, head_bottom),
                      (neck_end + d["head_length"], d["head_width"] / 2, head_bottom + d["head_height"]), "head")]


@_category("screwdriver", intents={"use": ("handle",), "hold": ("handle",), "lift_up": ("handle",),
                                   "hand_over": ("shaft",)},
           dims={"handle_length": (0.08, 0.11), "handle_diameter": (0.022, 0.032), "shaft_length": (0.06, 0.12),
                 "shaft_diameter": (0.005, 0.007)})
def _screwdriver(d):
    """A screwdriver lying along x: thick handle, thin shaft towards +x."""
    rh, rs, lh = d["handle_diameter"] / 2, d["shaft_diameter"] / 2, d["handle_length"]
    return [_capsule((rh, 0, rh), (lh - rh, 0, rh), rh, "handle"),
            _capsule((lh - rh, 0, rh), (lh + d["shaft_length"] - rs, 0, rh), rs, "shaft")]


@_category("scissors",
           intents={"use": ("handle",), "hold": ("handle",), "lift_up": ("blade",), "hand_over": ("blade",)},
           dims={"blade_length": (0.07, 0.10), "blade_width": (0.014, 0.02), "blade_thickness": (0.004, 0.005),
                 "handle_length": (0.06, 0.08), "handle_spread": (0.035, 0.05), "handle_diameter": (0.006, 0.008)})
def _scissors(d):
    """Closed scissors lying flat, pivot at the origin: the closed blades towards +x, and behind the pivot a
    triangular loop of three rods that the fingers go through (the two finger rings, merged)."""
    rh, hl, spread = d["handle_diameter"] / 2, d["handle_length"], d["handle_spread"]
    pivot, left, right = np.array([0, 0, rh]), np.array([-hl, spread / 2, rh]), np.array([-hl, -spread / 2, rh])
    overlap = 0.01  # the blades run this far behind the pivot
    return [_box_span((-overlap, -d["blade_width"] / 2, rh - d["blade_thickness"] / 2),
                      (d["blade_length"], d["blade_width"] / 2, rh + d["blade_thickness"] / 2), "blade"),
            _capsule(pivot, left, rh, "handle"), _capsule(pivot, right, rh, "handle"),
            _capsule(left, right, rh, "handle")]


@_category("pliers", intents={"use": ("handle",), "hold": ("handle",), "lift_up": ("handle",), "hand_over": ("jaw",)},
           dims={"jaw_length": (0.035, 0.055), "jaw_width": (0.014, 0.02), "jaw_thickness": (0.008, 0.012),
                 "handle_length": (0.10, 0.13), "handle_spread": (0.035, 0.055), "handle_diameter": (0.012, 0.018)})
def _pliers(d):
    """Pliers (OakInk's "pincer") lying flat, pivot at the origin: closed jaws towards +x, two handles
    spreading apart behind the pivot."""
    rh = d["handle_diameter"] / 2
    z = max(rh, d["jaw_thickness"] / 2)  # the thicker of jaw and handles rests on the table
    pivot = np.array([0, 0, z])
    return [_box_span((-0.01, -d["jaw_width"] / 2, z - d["jaw_thickness"] / 2),
                      (d["jaw_length"], d["jaw_width"] / 2, z + d["jaw_thickness"] / 2), "jaw"),
            *(_capsule(pivot, (-d["handle_length"] + rh, side * d["handle_spread"] / 2, z), rh, "handle")
              for side in (-1, 1))]


@_category("wrench", intents={"use": ("handle",), "hold": ("handle",), "lift_up": ("handle",), "hand_over": ("head",)},
           dims={"length": (0.12, 0.20), "shaft_width": (0.012, 0.018), "shaft_thickness": (0.005, 0.007),
                 "head_length": (0.025, 0.035), "head_width": (0.028, 0.04), "head_thickness": (0.008, 0.011),
                 "ring_width": (0.02, 0.03)})
def _wrench(d):
    """A combination wrench lying flat along x: flat shaft, an open-jaw head at +x (solid here) and a
    rounded ring end across the shaft at -x. The heads are thicker than the shaft, as on real ones."""
    L, t = d["length"], d["head_thickness"]
    rr = t / 2  # the ring end is as thick as the head
    return [_box_span((-L / 2, -d["shaft_width"] / 2, t / 2 - d["shaft_thickness"] / 2),
                      (L / 2, d["shaft_width"] / 2, t / 2 + d["shaft_thickness"] / 2), "handle"),
            _box_span((L / 2 - 0.005, -d["head_width"] / 2, 0), (L / 2 + d["head_length"], d["head_width"] / 2, t),
                      "head"),
            _capsule((-L / 2, -d["ring_width"] / 2 + rr, rr), (-L / 2, d["ring_width"] / 2 - rr, rr), rr, "head")]


@_category("hammer", intents={"use": ("handle",), "hold": ("handle",), "lift_up": ("handle",), "hand_over": ("head",)},
           dims={"length": (0.22, 0.30), "handle_diameter": (0.02, 0.026), "head_length": (0.08, 0.11),
                 "head_width": (0.026, 0.032)})
def _hammer(d):
    """A hammer lying on its side: handle along x, the head across it (along y) at +x."""
    rh, hw, L = d["handle_diameter"] / 2, d["head_width"], d["length"]
    z = hw / 2  # the handle's axis at the head's mid-height; it is thinner than the head
    return [_capsule((rh, 0, z), (L - hw / 2, 0, z), rh, "handle"),
            _box_span((L - hw, -d["head_length"] / 2, 0), (L, d["head_length"] / 2, hw), "head")]


@_category("frying_pan",
           intents={"use": ("handle",), "hold": ("handle",), "lift_up": ("handle",), "hand_over": ("pan",)},
           dims={"width": (0.14, 0.18), "height": (0.03, 0.045), "handle_length": (0.10, 0.12),
                 "handle_diameter": (0.02, 0.028)})
def _frying_pan(d):
    """A small square (grill) pan with a straight handle towards -x at the rim's height."""
    w, h, rh = d["width"], d["height"], d["handle_diameter"] / 2
    z = h - rh
    return [_box((0, 0, h / 2), (w / 2, w / 2, h / 2), "pan"),
            _capsule((-w / 2 + 0.01, 0, z), (-w / 2 - d["handle_length"] + rh, 0, z), rh, "handle")]


@_category("power_drill", intents={"use": ("handle", "trigger"), "hold": ("handle",), "lift_up": ("handle",),
                                   "hand_over": ("body",)},
           dims={"body_length": (0.15, 0.20), "body_height": (0.055, 0.07), "body_width": (0.05, 0.065),
                 "chuck_length": (0.04, 0.06), "chuck_diameter": (0.025, 0.035), "grip_length": (0.08, 0.10),
                 "grip_diameter": (0.035, 0.045), "battery_length": (0.08, 0.10), "battery_width": (0.06, 0.075),
                 "battery_height": (0.03, 0.04), "trigger_length": (0.02, 0.03), "trigger_diameter": (0.008, 0.012)})
def _power_drill(d):
    """A cordless drill standing on its battery: grip up from the battery, the motor body across its top,
    the chuck at +x, the trigger in front of the grip under the body."""
    bh, rg, rt = d["battery_height"], d["grip_diameter"] / 2, d["trigger_diameter"] / 2
    body_z = bh + d["grip_length"]  # the body's underside, at the grip's upper end-cap centre
    L, hb = d["body_length"], d["body_height"]
    front = 0.7 * L  # the body reaches this far in front of the grip's axis
    zc = body_z + hb / 2
    x_trigger = rg + rt + 0.004  # just in front of the grip
    return [
        _box((0, 0, bh / 2), (d["battery_length"] / 2, d["battery_width"] / 2, bh / 2), "battery"),
        _capsule((0, 0, max(bh / 2, rg)), (0, 0, body_z), rg, "handle"),  # from inside the battery, not below it
        _box_span((front - L, -d["body_width"] / 2, body_z), (front, d["body_width"] / 2, body_z + hb), "body"),
        _capsule((front, 0, zc), (front + d["chuck_length"] - d["chuck_diameter"] / 2, 0, zc),
                 d["chuck_diameter"] / 2, "chuck"),
        _capsule((x_trigger, 0, body_z), (x_trigger, 0, body_z - d["trigger_length"]), rt, "trigger"),
    ]


@_category("trigger_sprayer", intents={"use": ("handle", "trigger"), "hold": ("handle",), "lift_up": ("head",),
                                       "hand_over": ("head",)},
           dims={"head_length": (0.10, 0.14), "head_height": (0.03, 0.04), "head_width": (0.028, 0.035),
                 "grip_length": (0.08, 0.11), "grip_diameter": (0.022, 0.028), "trigger_length": (0.035, 0.05),
                 "trigger_diameter": (0.008, 0.012), "nozzle_length": (0.015, 0.025)})
def _trigger_sprayer(d):
    """A pistol-grip sprayer (a hose nozzle or water gun; the bottle kind is spray_bottle) lying on its
    side: head along x, nozzle at +x, the grip leaning back 15 degrees, the trigger in front of it. Its
    "up" is +y here."""
    L, hh, hw = d["head_length"], d["head_height"], d["head_width"]
    rg, rt, z = d["grip_diameter"] / 2, d["trigger_diameter"] / 2, hw / 2
    lean = np.deg2rad(15.0)  # a pistol grip's rake
    grip_top = np.array([0.25 * L, -hh / 2 + rg, z])  # inside the head
    grip_bottom = grip_top + d["grip_length"] * np.array([-np.sin(lean), -np.cos(lean), 0])
    x_trigger = grip_top[0] + rg + rt + 0.015  # a finger's width in front of the grip
    rn = 0.3 * hh  # nozzle radius
    return [_box((L / 2, 0, z), (L / 2, hh / 2, hw / 2), "head"),
            _capsule((L, 0, z), (L + d["nozzle_length"] - rn, 0, z), rn, "head"),
            _capsule(grip_top, grip_bottom, rg, "handle"),
            _capsule((x_trigger, -hh / 2, z), (x_trigger - 0.005, -hh / 2 - d["trigger_length"], z), rt, "trigger")]


@_category("flashlight", intents={"use": ("body", "switch"), "hold": ("body",), "lift_up": ("body",),
                                  "hand_over": ("head",)},
           dims={"body_length": (0.10, 0.16), "body_diameter": (0.022, 0.03), "head_length": (0.035, 0.05),
                 "head_diameter": (0.034, 0.044), "switch_diameter": (0.008, 0.01)})
def _flashlight(d):
    """A torch lying along x: body, a wider head at +x, a switch button on top of the body."""
    rb, rh, lb = d["body_diameter"] / 2, d["head_diameter"] / 2, d["body_length"]
    z = rh  # the wider head rests on the table
    return [_capsule((rb, 0, z), (lb, 0, z), rb, "body"),
            _capsule((lb - 0.01 + rh, 0, z), (lb + d["head_length"] - rh, 0, z), rh, "head"),
            _sphere((0.6 * lb, 0, z + rb), d["switch_diameter"] / 2, "switch")]  # half sunk into the body


@_category("stapler", intents={"use": ("top",), "hold": ("top", "base"), "lift_up": ("base",), "hand_over": ("base",)},
           dims={"length": (0.12, 0.18), "width": (0.03, 0.045), "base_height": (0.008, 0.012),
                 "top_height": (0.022, 0.032), "jaw_gap": (0.004, 0.008)})
def _stapler(d):
    """A desk stapler along x: a base plate and the top arm above it, joined by a hinge at -x; the gap
    between them is where the paper goes."""
    L, w, hb, gap = d["length"], d["width"], d["base_height"], d["jaw_gap"]
    rh = gap / 2 + 0.003  # the hinge pin overlaps base and arm by 3 mm
    x_hinge = -L / 2 + rh
    return [_box((0, 0, hb / 2), (L / 2, w / 2, hb / 2), "base"),
            _box_span((-L / 2, -0.45 * w, hb + gap), (0.45 * L, 0.45 * w, hb + gap + d["top_height"]), "top"),
            _capsule((x_hinge, -0.4 * w, hb + gap / 2), (x_hinge, 0.4 * w, hb + gap / 2), rh, "base")]


# Electronics ---------------------------------------------------------------------------------------------


@_category("phone", intents={"use": ("body",), "hold": ("body",), "lift_up": ("body",), "hand_over": ("body",)},
           dims={"length": (0.14, 0.165), "width": (0.065, 0.078), "thickness": (0.007, 0.009)})
def _phone(d):
    """A smartphone lying screen up."""
    return [_box((0, 0, d["thickness"] / 2), (d["length"] / 2, d["width"] / 2, d["thickness"] / 2), "body")]


@_category("remote", intents={"use": ("body", "buttons"), "hold": ("body",), "lift_up": ("body",),
                              "hand_over": ("body",)},
           dims={"length": (0.15, 0.21), "width": (0.04, 0.055), "thickness": (0.015, 0.025),
                 "buttons_length": (0.04, 0.07), "buttons_height": (0.004, 0.006)})
def _remote(d):
    """A TV remote lying along x, with a raised button pad at its +x end."""
    L, w, t = d["length"], d["width"], d["thickness"]
    return [_box((0, 0, t / 2), (L / 2, w / 2, t / 2), "body"),
            _box_span((L / 2 - 0.01 - d["buttons_length"], -0.35 * w, t - 0.001),
                      (L / 2 - 0.01, 0.35 * w, t - 0.001 + d["buttons_height"]), "buttons")]


@_category("game_controller",
           intents={"use": ("grip",), "hold": ("grip",), "lift_up": ("body",), "hand_over": ("body",)},
           dims={"body_width": (0.08, 0.10), "body_depth": (0.045, 0.06), "body_height": (0.025, 0.035),
                 "grip_length": (0.05, 0.07), "grip_diameter": (0.03, 0.04)})
def _game_controller(d):
    """A gamepad lying face up, its long side along x: a central body and two grips that reach back (-y)
    and outwards at 30 degrees."""
    bw, rg = d["body_width"], d["grip_diameter"] / 2
    z = max(rg, d["body_height"] / 2)  # whichever is thicker rests on the table
    splay = np.deg2rad(30.0)
    parts = [_box((0, 0, z), (bw / 2, d["body_depth"] / 2, d["body_height"] / 2), "body")]
    for side in (-1, 1):
        root = np.array([side * 0.35 * bw, 0, z])
        parts.append(_capsule(root, root + d["grip_length"] * np.array([side * np.sin(splay), -np.cos(splay), 0]),
                              rg, "grip"))
    return parts


@_category("mouse", intents={"use": ("body", "buttons"), "hold": ("body",), "lift_up": ("body",),
                             "hand_over": ("body",)},
           dims={"length": (0.10, 0.125), "width": (0.055, 0.07), "body_height": (0.02, 0.025),
                 "hump_diameter": (0.026, 0.036)})
def _mouse(d):
    """A computer mouse along x (buttons at +x): a flat body, a rounded hump along its top for the palm,
    and the button panel on the front half."""
    L, w, hb, rh = d["length"], d["width"], d["body_height"], d["hump_diameter"] / 2
    return [_box((0, 0, hb / 2), (L / 2, w / 2, hb / 2), "body"),
            _capsule((-L / 2 + rh + 0.005, 0, hb), (L / 2 - rh - 0.005, 0, hb), rh, "body"),
            _box_span((0.1 * L, -0.4 * w, hb - 0.002), (L / 2, 0.4 * w, hb + 0.004), "buttons")]


@_category("camera", intents={"use": ("grip", "shutter"), "hold": ("body",), "lift_up": ("body",),
                              "hand_over": ("body",)},
           dims={"width": (0.10, 0.13), "depth": (0.035, 0.05), "height": (0.06, 0.08), "grip_width": (0.02, 0.03),
                 "grip_depth": (0.01, 0.02), "lens_diameter": (0.04, 0.055), "lens_length": (0.03, 0.05),
                 "shutter_diameter": (0.008, 0.01)})
def _camera(d):
    """A compact camera standing on its base, lens towards -y: body, a hand grip at its +x end that
    bulges forward, the lens, a shutter button on top of the grip."""
    w, dp, h, gw = d["width"], d["depth"], d["height"], d["grip_width"]
    rl, rs = d["lens_diameter"] / 2, d["shutter_diameter"] / 2
    x_lens, x_grip = -0.1 * w, w / 2 - gw / 2
    return [_box((0, 0, h / 2), (w / 2, dp / 2, h / 2), "body"),
            _box_span((w / 2 - gw, -dp / 2 - d["grip_depth"], 0), (w / 2, dp / 2, 0.95 * h), "grip"),
            # the lens's back end cap sits in the body, behind its front face
            _capsule((x_lens, -dp / 2, h / 2), (x_lens, -dp / 2 - d["lens_length"] + rl, h / 2), rl, "lens"),
            _capsule((x_grip, -dp / 4, h - 0.05 * h), (x_grip, -dp / 4, h + 0.003), rs, "shutter")]


@_category("headphones", intents={"use": ("headband",), "hold": ("headband",), "lift_up": ("headband",),
                                  "hand_over": ("ear_cup",)},
           dims={"head_width": (0.13, 0.17), "band_height": (0.12, 0.16), "cup_size": (0.06, 0.08),
                 "cup_thickness": (0.025, 0.04), "band_diameter": (0.012, 0.018)})
def _headphones(d):
    """Over-ear headphones lying flat: the two ear cups stand on their edges facing each other across y,
    the headband (three rods) arches from their +x edges towards +x, at the cups' mid-height."""
    w, cs, ct = d["head_width"], d["cup_size"], d["cup_thickness"]
    z, rb = cs / 2, d["band_diameter"] / 2
    parts = [_box((0, side * (w + ct) / 2, cs / 2), (cs / 2, ct / 2, cs / 2), "ear_cup") for side in (-1, 1)]
    arch = [(0.25 * cs, -(w + ct) / 2, z), (d["band_height"], -w / 4, z), (d["band_height"], w / 4, z),
            (0.25 * cs, (w + ct) / 2, z)]  # the ends are inside the cups
    parts += [_capsule(a, b, rb, "headband") for a, b in zip(arch[:-1], arch[1:], strict=True)]
    return parts


@_category("binoculars", intents={"use": ("barrel",), "hold": ("barrel",), "lift_up": ("bridge",),
                                  "hand_over": ("bridge",)},
           dims={"barrel_length": (0.10, 0.14), "barrel_diameter": (0.035, 0.05), "barrel_gap": (0.004, 0.012),
                 "bridge_length": (0.04, 0.07), "bridge_thickness": (0.015, 0.025)})
def _binoculars(d):
    """Binoculars lying on their barrels (along x), a bridge between them."""
    rb, L = d["barrel_diameter"] / 2, d["barrel_length"]
    half_sep = rb + d["barrel_gap"] / 2  # barrel axis to the middle
    parts = [_capsule((-L / 2 + rb, side * half_sep, rb), (L / 2 - rb, side * half_sep, rb), rb, "barrel")
             for side in (-1, 1)]
    return parts + [_box((0, 0, rb), (d["bridge_length"] / 2, half_sep, d["bridge_thickness"] / 2), "bridge")]


@_category("lightbulb", intents={"use": ("bulb",), "hold": ("bulb",), "lift_up": ("bulb",), "hand_over": ("base",)},
           dims={"bulb_diameter": (0.055, 0.07), "neck_length": (0.015, 0.025), "neck_diameter": (0.03, 0.04),
                 "base_length": (0.022, 0.028), "base_diameter": (0.026, 0.028)})
def _lightbulb(d):
    """A light bulb lying on its side along x: the glass globe, its neck and the screw base (E27) at -x."""
    R, rn, rs = d["bulb_diameter"] / 2, d["neck_diameter"] / 2, d["base_diameter"] / 2
    neck_end = np.array([-R - d["neck_length"], 0, R])
    return [_sphere((0, 0, R), R, "bulb"),
            _capsule((-0.6 * R, 0, R), neck_end, rn, "bulb"),
            _capsule(neck_end, neck_end - (d["base_length"] - rs, 0, 0), rs, "base")]


# Food, toiletries and boxes ------------------------------------------------------------------------------


@_category("ball", intents={"hold": ("body",), "lift_up": ("body",), "hand_over": ("body",)},
           dims={"diameter": (0.06, 0.10)})
def _ball(d):
    """A ball the size of an apple or an orange (OakInk's "apple" without the stem)."""
    return [_sphere((0, 0, d["diameter"] / 2), d["diameter"] / 2, "body")]


@_category("apple", intents={"use": ("body",), "hold": ("body",), "lift_up": ("body",), "hand_over": ("body",)},
           dims={"diameter": (0.065, 0.09), "stem_length": (0.01, 0.02), "stem_diameter": (0.0045, 0.0055)})
def _apple(d):
    """An apple: a sphere with its stem on top."""
    R = d["diameter"] / 2
    return [_sphere((0, 0, R), R, "body"), _capsule((0, 0, 2 * R - 0.003), (0, 0, 2 * R + d["stem_length"]),
                                                    d["stem_diameter"] / 2, "stem")]


@_category("banana", intents={"use": ("stem",), "hold": ("body",), "lift_up": ("body",), "hand_over": ("body",)},
           dims={"length": (0.16, 0.21), "bend": (0.02, 0.04), "diameter": (0.03, 0.04),
                 "end_diameter": (0.018, 0.026)})
def _banana(d):
    """A banana lying flat, curved in the xy-plane: three rods on a circular arc whose chord (between the
    end rods' cap centres) is `length` and whose middle stands `bend` off the chord; thinner at the ends."""
    chord, bend = d["length"], d["bend"]
    rho = (chord**2 / 4 + bend**2) / (2 * bend)  # the arc's radius, from its chord and sagitta
    phi = np.arcsin(chord / (2 * rho))  # half the arc's angle
    r, re = d["diameter"] / 2, d["end_diameter"] / 2
    pts = [np.array([rho * np.sin(t), rho * (np.cos(t) - np.cos(phi)), r]) for t in np.linspace(-phi, phi, 4)]
    return [_capsule(pts[0], pts[1], re, "stem"), _capsule(pts[1], pts[2], r, "body"),
            _capsule(pts[2], pts[3], re, "tip")]


@_category("squeezable", intents={"use": ("body",), "hold": ("body",), "lift_up": ("body",), "hand_over": ("cap",)},
           dims={"length": (0.10, 0.16), "width": (0.035, 0.05), "thickness": (0.022, 0.032),
                 "crimp_width": (0.045, 0.055), "crimp_length": (0.01, 0.015), "crimp_thickness": (0.004, 0.005),
                 "cap_diameter": (0.016, 0.022), "cap_length": (0.012, 0.02)})
def _squeezable(d):
    """A squeeze tube (toothpaste, cream) lying flat along x: the tube, its crimped end at -x, the cap at +x."""
    L, t, rc = d["length"], d["thickness"], d["cap_diameter"] / 2
    cl = d["crimp_length"]
    return [_box((0, 0, t / 2), (L / 2, d["width"] / 2, t / 2), "body"),
            _box((-L / 2 - cl / 2 + 0.003, 0, t / 2), (cl / 2, d["crimp_width"] / 2, d["crimp_thickness"] / 2),
                 "crimp"),  # 3 mm of the crimp inside the tube
            _capsule((L / 2, 0, t / 2), (L / 2 + d["cap_length"] - rc, 0, t / 2), rc, "cap")]


@_category("box", intents={"hold": ("body",), "lift_up": ("body",), "hand_over": ("body",)},
           dims={"length": (0.06, 0.15), "width": (0.05, 0.12), "height": (0.03, 0.10)})
def _box_category(d):
    """A cardboard box (tea, tissues, a parcel)."""
    return [_box((0, 0, d["height"] / 2), (d["length"] / 2, d["width"] / 2, d["height"] / 2), "body")]


# ---------------------------------------------------------------------------------------------------------
# CHECKS


def _model(parts: list[Part]) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The parts as static geoms of a bare model, positioned (for MuJoCo's geom-geom distances)."""
    spec = mujoco.MjSpec()
    types = {"box": mujoco.mjtGeom.mjGEOM_BOX, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
             "sphere": mujoco.mjtGeom.mjGEOM_SPHERE}
    for part in parts:
        spec.worldbody.add_geom(type=types[part.kind], size=list(part.size) + [0.0] * (3 - len(part.size)),
                                pos=part.pos, quat=part.quat)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return model, data


def connected_components(parts: list[Part], tolerance: float = CONTACT_TOLERANCE) -> list[list[int]]:
    """Groups of part indices that touch or overlap (signed distance <= tolerance), transitively."""
    model, data = _model(parts)
    group = list(range(len(parts)))  # union-find parents

    def root(i):
        while group[i] != i:
            i = group[i]
        return i

    for i in range(len(parts)):
        for j in range(i + 1, len(parts)):
            if mujoco.mj_geomDistance(model, data, i, j, 2 * tolerance, None) <= tolerance:
                group[root(j)] = root(i)
    components: dict[int, list[int]] = {}
    for i in range(len(parts)):
        components.setdefault(root(i), []).append(i)
    return list(components.values())


def thinnest(part: Part) -> float:
    """The part's smallest full dimension (m): a box's thinnest side, a capsule's or a sphere's diameter."""
    return 2 * min(part.size) if part.kind == "box" else 2 * part.size[0]


def check_parts(name: str, parts: list[Part]) -> None:
    """Raises ValueError, naming the object and the problem, unless the parts are boxes, capsules and
    spheres that fit the scene's geom slots, none thinner than MIN_THICKNESS, forming one rigid body."""
    kinds = [p.kind for p in parts]
    if set(kinds) - {"box", "capsule", "sphere"}:
        raise ValueError(f"{name}: part kinds must be box, capsule or sphere, got {sorted(set(kinds))}")
    num_boxes, num_round = kinds.count("box"), len(kinds) - kinds.count("box")
    if num_boxes > scene.NUM_BOX_SLOTS or num_round > scene.NUM_CAPSULE_SLOTS:
        raise ValueError(f"{name}: {num_boxes} boxes and {num_round} capsules/spheres do not fit the scene's "
                         f"{scene.NUM_BOX_SLOTS} box and {scene.NUM_CAPSULE_SLOTS} capsule slots")
    for p in parts:
        if thinnest(p) < MIN_THICKNESS - 1e-9:
            raise ValueError(f"{name}: its {p.kind} {p.label!r} is {thinnest(p) * 1e3:.1f} mm thin, "
                             f"under MIN_THICKNESS = {MIN_THICKNESS * 1e3:.0f} mm")
    components = connected_components(parts)
    if len(components) > 1:
        labels = [[parts[i].label for i in c] for c in components]
        raise ValueError(f"{name}: its parts form {len(components)} separate bodies: {labels}")


# ---------------------------------------------------------------------------------------------------------
# SAMPLING


def _rng(category: str, instance: int, seed: int, stream: int) -> np.random.Generator:
    # the category enters as a hash of its name, not its index, so adding categories changes no other's objects
    return np.random.default_rng([seed, zlib.crc32(category.encode()), instance, stream])


_DIMS_STREAM, _POINTS_STREAM = 0, 1  # independent random streams of one instance


def sample_dims(category: str, instance: int, seed: int) -> dict[str, float]:
    """The dimensions (category.dims' names -> metres) of instance `instance` of `category`, each uniform in
    its range; cheap, nothing is built."""
    if category not in CATEGORIES:
        raise ValueError(f"unknown object category {category!r}; known: {', '.join(CATEGORIES)}")
    rng = _rng(category, instance, seed, _DIMS_STREAM)
    return {dim: float(rng.uniform(lo, hi)) for dim, (lo, hi) in CATEGORIES[category].dims.items()}


def sample_object(category: str, instance: int, seed: int) -> tuple[ObjectGeometry, dict[str, float]]:
    """Instance `instance` of `category`, a pure function of (category, instance, seed).

    Returns:
        The object, named f"{category}_{instance:03d}", with its frame at the centre of mass, and its
        sampled dimensions (`sample_dims`).
    """
    dims = sample_dims(category, instance, seed)
    cat, name = CATEGORIES[category], f"{category}_{instance:03d}"
    parts = cat.build(dims)
    check_parts(name, parts)
    missing = {label for labels in cat.intents.values() for label in labels} - {p.label for p in parts}
    if missing:
        raise ValueError(f"{name}: its intents name part labels {sorted(missing)} that none of its parts has")
    point_seed = int(_rng(category, instance, seed, _POINTS_STREAM).integers(2**31))
    return make_object(name, category, parts, seed=point_seed), dims


def generate(num_per_category: int | dict[str, int], seed: int,
             categories=None) -> list[tuple[ObjectGeometry, int, dict[str, float]]]:
    """An object set: instances 0 .. n-1 of each category.

    Args:
        num_per_category: instances per category, one count for all or a dict category -> count.
        seed: the data set's seed; the same seed gives the same objects.
        categories: the categories to build, in this order (default: the dict's keys, else all of CATEGORIES).

    Returns:
        (object, instance, sampled dims) per object, category by category.
    """
    if categories is None:
        categories = list(num_per_category) if isinstance(num_per_category, dict) else list(CATEGORIES)
    out = []
    for category in categories:
        n = num_per_category[category] if isinstance(num_per_category, dict) else num_per_category
        for instance in range(n):
            obj, dims = sample_object(category, instance, seed)
            out.append((obj, instance, dims))
    return out
