"""Decodes a `foxglove.SceneUpdate` (protobuf) by hand, from the protobuf wire format and the
field numbers of Foxglove's published schemas (foxglove/schemas: SceneUpdate.proto,
SceneEntity.proto, LinePrimitive.proto, SpherePrimitive.proto, Point3.proto, Color.proto,
KeyValuePair.proto, Pose.proto, Vector3.proto), with no protobuf library and not the foxglove
crate: it checks the bytes the server sends and the recording holds.

    decode_scene(payload) -> [{"id", "frame_id", "metadata": {k: v}, "lines": [{"points":
        [[x, y, z], ...], "color": [r, g, b, a]}], "spheres": [{"position": [x, y, z],
        "color": [r, g, b, a]}]}, ...]
"""

import struct

# Wire types.
VARINT, I64, LEN, I32 = 0, 1, 2, 5


def _varint(b, i):
    n = shift = 0
    while True:
        c = b[i]
        i += 1
        n |= (c & 0x7F) << shift
        shift += 7
        if not c & 0x80:
            return n, i


def fields(b):
    """Yields (field number, wire type, value) of one message: an int for VARINT, the 8 or 4
    bytes for I64 / I32, the bytes for LEN."""
    i = 0
    while i < len(b):
        key, i = _varint(b, i)
        num, wt = key >> 3, key & 7
        if wt == VARINT:
            v, i = _varint(b, i)
        elif wt == I64:
            v, i = b[i:i + 8], i + 8
        elif wt == LEN:
            n, i = _varint(b, i)
            v, i = b[i:i + n], i + n
        elif wt == I32:
            v, i = b[i:i + 4], i + 4
        else:
            raise ValueError(f"wire type {wt} of field {num}")
        yield num, wt, v


def _double(v):
    return struct.unpack("<d", v)[0]


def _xyz(b):
    """Point3 / Vector3: x = 1, y = 2, z = 3 (doubles; proto3 leaves out zeros)."""
    p = [0.0, 0.0, 0.0]
    for num, wt, v in fields(b):
        if wt == I64 and 1 <= num <= 3:
            p[num - 1] = _double(v)
    return p


def _color(b):
    """Color: r = 1, g = 2, b = 3, a = 4."""
    c = [0.0, 0.0, 0.0, 0.0]
    for num, wt, v in fields(b):
        if wt == I64 and 1 <= num <= 4:
            c[num - 1] = _double(v)
    return c


def _line(b):
    """LinePrimitive: type = 1, pose = 2, thickness = 3, scale_invariant = 4, points = 5,
    color = 6, colors = 7, indices = 8."""
    out = {"type": 0, "points": [], "color": None}
    for num, wt, v in fields(b):
        if num == 1 and wt == VARINT:
            out["type"] = v
        elif num == 5 and wt == LEN:
            out["points"].append(_xyz(v))
        elif num == 6 and wt == LEN:
            out["color"] = _color(v)
    return out


def _sphere(b):
    """SpherePrimitive: pose = 1 (Pose: position = 1, orientation = 2), size = 2, color = 3."""
    out = {"position": [0.0, 0.0, 0.0], "color": None}
    for num, wt, v in fields(b):
        if num == 1 and wt == LEN:
            for pn, pwt, pv in fields(v):
                if pn == 1 and pwt == LEN:
                    out["position"] = _xyz(pv)
        elif num == 3 and wt == LEN:
            out["color"] = _color(v)
    return out


def _entity(b):
    """SceneEntity: timestamp = 1, frame_id = 2, id = 3, lifetime = 4, frame_locked = 5,
    metadata = 6 (KeyValuePair: key = 1, value = 2), arrows = 7, cubes = 8, spheres = 9,
    cylinders = 10, lines = 11, triangles = 12, texts = 13, models = 14."""
    out = {"id": "", "frame_id": "", "metadata": {}, "lines": [], "spheres": []}
    for num, wt, v in fields(b):
        if num == 2 and wt == LEN:
            out["frame_id"] = v.decode()
        elif num == 3 and wt == LEN:
            out["id"] = v.decode()
        elif num == 6 and wt == LEN:
            kv = {k: x.decode() for k, kwt, x in fields(v) if kwt == LEN}
            out["metadata"][kv.get(1, "")] = kv.get(2, "")
        elif num == 9 and wt == LEN:
            out["spheres"].append(_sphere(v))
        elif num == 11 and wt == LEN:
            out["lines"].append(_line(v))
    return out


def decode_scene(payload):
    """SceneUpdate: deletions = 1, entities = 2. Returns the entities."""
    return [_entity(v) for num, wt, v in fields(bytes(payload)) if num == 2 and wt == LEN]


def scene_summary(payload):
    """The scene as the tests compare it: the tick (the entities' metadata `tick`) and, per
    entity id, its line's points, its colour and its spheres' centres."""
    entities = decode_scene(payload)
    ticks = {e["metadata"].get("tick") for e in entities}
    if len(ticks) != 1:
        raise ValueError(f"the entities of one scene carry the ticks {ticks}")
    out = {"tick": int(ticks.pop()), "entities": {}}
    for e in entities:
        line = e["lines"][0]
        out["entities"][e["id"]] = {
            "frame_id": e["frame_id"],
            "line_type": line["type"],
            "points": line["points"],
            "color": line["color"],
            "spheres": [s["position"] for s in e["spheres"]],
        }
    return out
