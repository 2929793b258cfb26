#!/usr/bin/env python3
"""Writes the committed seed corpus fuzz/corpus/<target>/ from the project's real files (the
assets, the configs) and small files in the formats the project writes. Run from the repository
root: python3 fuzz/make_seeds.py [CAPTURE] — CAPTURE, a one-frame capture of the fixture's
settings (fuzz/src/lib.rs, capture_json), gives the capture/cameras JSON seeds."""
import json, os, struct, sys, zlib

A = "data/assets"
C = "fuzz/corpus"

def put(target, name, data):
    os.makedirs(f"{C}/{target}", exist_ok=True)
    with open(f"{C}/{target}/{name}", "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())

def head_lines(path, n):
    with open(path, "rb") as f:
        return b"".join(f.readline() for _ in range(n))

# OBJ: a cube with groups, UVs and normals; the base mesh's first 400 lines.
put("obj", "cube.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nvt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\n"
    "g body\nf 1/1/1 2/2/1 3/3/1\nf 1/1 3/3 4/2\ng joint-a\nf 1 5 6\nf 2//1 5//1 6//1\n")
put("obj", "base-head.obj", head_lines(f"{A}/makehuman/base.obj", 400))

# PLY: binary (as write_ply) with normals and a face, and ASCII with a quad.
h = b"ply\nformat binary_little_endian 1.0\ncomment twolayer, units: millimetres\nelement vertex 3\n" \
    b"property float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\n" \
    b"element face 1\nproperty list uchar int vertex_indices\nend_header\n"
v = [(0, 0, 0), (1, 0, 0), (0, 1, 0)]
body = b"".join(struct.pack("<6f", *p, 0, 0, 1) for p in v) + struct.pack("<B3i", 3, 0, 1, 2)
put("ply", "tri.ply", h + body)
put("ply", "quad-ascii.ply", "ply\nformat ascii 1.0\nelement vertex 4\nproperty double x\nproperty double y\n"
    "property double z\nproperty uchar red\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    "0 0 0 9\n1 0 0 9\n1 1 0 9\n0 1 0 9\n4 0 1 2 3\n")

# BVH: the CMU clip's hierarchy and 4 frames.
text = open(f"{A}/cmu/01_01.bvh").read()
m = text.index("MOTION")
frames = text[m:].splitlines()[3:7]
put("bvh", "01_01-head.bvh", text[:m] + f"MOTION\nFrames: {len(frames)}\nFrame Time: 0.0083333\n" + "\n".join(frames) + "\n")

# Rig: the bundled rig. Weights: the bundled file with 3 entries per joint.
put("rig", "rig.cmu_mb.json", open(f"{A}/makehuman/rigs/rig.cmu_mb.json", "rb").read())
w = json.load(open(f"{A}/makehuman/rigs/weights.cmu_mb.json"))
w["weights"] = {k: v[:3] for k, v in w["weights"].items()}
put("weights", "weights-short.json", json.dumps(w, indent=1))

# Targets: a face unit and the start of a shape target (gunzipped).
fu = sorted(f for f in os.listdir(f"{A}/faceunits") if f.endswith(".target"))[0]
put("target", fu, open(f"{A}/faceunits/{fu}", "rb").read()[:4000])
import gzip
st = sorted(f for f in os.listdir(f"{A}/makehuman/targets") if f.endswith(".target.gz"))[0]
put("target", st[:-3], gzip.open(f"{A}/makehuman/targets/{st}").read()[:4000])

# Images: a 4 × 4 RGB PNG and the bundled segmentation PNG (small enough); a JPEG when PIL is here.
def png(w, h, rows):
    raw = b"".join(b"\x00" + r for r in rows)
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)) + \
        chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
put("image", "4x4.png", png(4, 4, [bytes([x * 60, y * 60, 128] * 1)[0:3] * 4 for y in range(4) for x in [0]]))
try:
    from PIL import Image
    import io
    b = io.BytesIO()
    Image.new("RGB", (8, 8), (200, 30, 40)).save(b, "JPEG", quality=90)
    put("image", "8x8.jpg", b.getvalue())
except ImportError:
    pass

# safetensors: f32, f16 and u8 tensors (as data::tensors writes frames).
def safetensors(tensors):
    header, blob = {}, b""
    for name, (dtype, shape, data) in tensors.items():
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [len(blob), len(blob) + len(data)]}
        blob += data
    hj = json.dumps(header, separators=(",", ":")).encode()
    hj += b" " * ((8 - len(hj) % 8) % 8)
    return struct.pack("<Q", len(hj)) + hj + blob
put("safetensors", "frame.safetensors", safetensors({
    "body.geometry": ("F32", [3, 2, 2], struct.pack("<12f", *range(12))),
    "body.view_dir": ("F16", [1, 3, 2, 2], struct.pack("<12e", *[0.5] * 12)),
    "body.texture": ("U8", [1, 3, 2, 2], bytes(range(12))),
}))

# TOML configs: every bundled one.
for f in sorted(os.listdir("configs")):
    put("toml_config", f, open(f"configs/{f}", "rb").read())

# GLB: a textured triangle with one morph target (as geometry::gltf writes them).
def glb():
    bin_ = struct.pack("<9f", 0, 0, 0, 0.001, 0, 0, 0, 0.001, 0) + struct.pack("<6f", 0, 1, 1, 1, 0, 0) + \
        struct.pack("<3I", 0, 1, 2) + struct.pack("<9f", *[0.0005] * 9)
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0, "name": "body"}],
           "buffers": [{"byteLength": len(bin_)}],
           "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36}, {"buffer": 0, "byteOffset": 36, "byteLength": 24},
                           {"buffer": 0, "byteOffset": 60, "byteLength": 12}, {"buffer": 0, "byteOffset": 72, "byteLength": 36}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [0.001, 0.001, 0]},
                         {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC2"},
                         {"bufferView": 2, "componentType": 5125, "count": 3, "type": "SCALAR"},
                         {"bufferView": 3, "componentType": 5126, "count": 3, "type": "VEC3"}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "targets": [{"POSITION": 3}]}]}]}
    j = json.dumps(doc).encode()
    j += b" " * ((4 - len(j) % 4) % 4)
    body = struct.pack("<II", len(j), 0x4E4F534A) + j + struct.pack("<II", len(bin_), 0x004E4942) + bin_
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body
put("glb", "triangle.glb", glb())

# Checkpoint manifests: the fixture's own (fuzz/src/lib.rs writes the same files).
import hashlib
state = json.dumps({"iteration": 7, "seed": 3, "epoch_len": 12, "recent_losses": [1.5, 2.5], "config_hash": "abc"}, indent=2)
files = {"config.json": b"{}", "model.bpk": b"records", "optim.bpk": b"records", "state.json": state.encode()}
put("checkpoint_manifest", "manifest.json", json.dumps({k: hashlib.sha256(v).hexdigest() for k, v in sorted(files.items())}, indent=2))

# Capture and cameras JSON (first byte: 0 = capture.json, 1 = cameras.json).
if len(sys.argv) > 1:
    cap = sys.argv[1]
    put("capture_json", "capture.json", b"\x00" + open(f"{cap}/capture.json", "rb").read())
    put("capture_json", "cameras.json", b"\x01" + open(f"{cap}/cameras.json", "rb").read())
