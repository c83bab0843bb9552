"""Writes scene folders in mvhr infer's output layout (and matching ground-truth bundles) with known geometry, for
the viewer's browser test and scripts/bench_viewer.py. Needs numpy and cv2 (Debian python3-numpy, python3-opencv)
and the mvhr binary (for the generated test body and its posed meshes).

    body = make_body(mvhr, tmp)                       # the generated SMPL-compatible test body (.npz)
    person = pose_person(mvhr, body, tmp, [x, y, z])  # {"joints", "obj", "smpl"}
"""
import json
import math
import os
import subprocess

import cv2
import numpy as np

SH_C0 = 0.28209479177387814


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError("%s failed (%d): %s" % (" ".join(cmd), r.returncode, r.stderr))
    return r


def make_body(mvhr, tmp):
    path = os.path.join(tmp, "body.npz")
    run([mvhr, "smpl", "--make-test-body", path])
    return path


def pose_person(mvhr, body, tmp, transl, tag):
    """An upright body (the model's +y up turned to image-down y: a half turn about x) standing at `transl`."""
    smpl = {"global_orient": [math.pi, 0.0, 0.0], "body_pose": [0.0] * 69, "betas": [], "transl": list(transl)}
    params = os.path.join(tmp, "params_%s.json" % tag)
    with open(params, "w") as f:
        json.dump(smpl, f)
    out_json, out_obj = os.path.join(tmp, "posed_%s.json" % tag), os.path.join(tmp, "posed_%s.obj" % tag)
    run([mvhr, "smpl", "--model", body, "--params", params, "--out", out_json])
    run([mvhr, "smpl", "--model", body, "--params", params, "--out", out_obj])
    with open(out_json) as f:
        posed = json.load(f)
    return {"joints": np.array(posed["joints"], dtype=np.float64), "obj": out_obj, "smpl": dict(smpl, scale=1.0)}


def look_at(name, centre, target, width, height, f, cx=None, cy=None):
    """A camera (the cameras.json layout: world-to-camera R row-major, t) at `centre` looking at `target`, image y
    pointing down (the world's +y); the principal point at the image centre unless given."""
    c, t = np.asarray(centre, float), np.asarray(target, float)
    z = t - c
    z /= np.linalg.norm(z)
    x = np.cross(np.array([0.0, 1.0, 0.0]), z)  # right, for a camera whose down is +y
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return {"name": name, "width": width, "height": height, "fx": f, "fy": f,
            "cx": width / 2.0 if cx is None else cx, "cy": height / 2.0 if cy is None else cy, "R": R.reshape(-1).tolist(), "t": (-R @ c).tolist()}


def project(cam, points):
    R, t = np.array(cam["R"]).reshape(3, 3), np.array(cam["t"])
    pc = np.asarray(points) @ R.T + t
    return np.stack([cam["fx"] * pc[:, 0] / pc[:, 2] + cam["cx"], cam["fy"] * pc[:, 1] / pc[:, 2] + cam["cy"]], 1)


def moved_camera(cam, s, Rs, ts):
    """The camera seeing the world moved by x -> s Rs x + ts (the same image)."""
    R, t = np.array(cam["R"]).reshape(3, 3), np.array(cam["t"])
    c = -R.T @ t
    R2 = R @ Rs.T
    c2 = s * Rs @ c + ts
    return dict(cam, R=R2.reshape(-1).tolist(), t=(-R2 @ c2).tolist())


def write_ply(path, xyz, rgb, h, instance):
    """Gaussians in the 3DGS layout with mvhr's extra properties; colour through the degree-0 SH coefficient."""
    n = len(xyz)
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1",
             "scale_2", "rot_0", "rot_1", "rot_2", "rot_3", "human_confidence", "instance"]
    a = np.zeros((n, len(names)), dtype="<f4")
    a[:, 0:3] = xyz
    a[:, 6:9] = (np.asarray(rgb, float) - 0.5) / SH_C0
    a[:, 9] = 2.0
    a[:, 10:13] = math.log(0.01)
    a[:, 13] = 1.0
    a[:, 17] = h
    a[:, 18] = instance
    header = "ply\nformat binary_little_endian 1.0\nelement vertex %d\n" % n
    header += "".join("property float %s\n" % p for p in names) + "end_header\n"
    with open(path, "wb") as f:
        f.write(header.encode())
        f.write(a.tobytes())


def write_scene(out, name, cameras, persons, tokens, found_in, overlays=True):
    """An inference output folder: predictions.json, meshes, gaussians.ply, instance maps, overlays.
    persons: [{"id", "joints", "obj", "smpl"}]; tokens: (xyz, rgb, h, instance); found_in: view -> [ids]."""
    os.makedirs(os.path.join(out, "meshes"), exist_ok=True)
    view_instances = {}
    for cam in cameras:
        v = cam["name"]
        os.makedirs(os.path.join(out, "views", v), exist_ok=True)
        m = np.zeros((cam["height"], cam["width"]), np.uint16)
        for k, pid in enumerate(found_in.get(v, [])):
            m[4 + 6 * k:8 + 6 * k, 4:8] = pid
        cv2.imwrite(os.path.join(out, "views", v, "instances.png"), m)
        view_instances[v] = "views/%s/instances.png" % v
        if overlays:
            os.makedirs(os.path.join(out, "overlays"), exist_ok=True)
            img = np.full((cam["height"], cam["width"], 3), 90, np.uint8)
            cv2.putText(img, v, (8, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2)
            cv2.imwrite(os.path.join(out, "overlays", v + ".png"), img)
    for p in persons:
        with open(p["obj"]) as f, open(os.path.join(out, "meshes", "person_%d.obj" % p["id"]), "w") as g:
            g.write(f.read())
    write_ply(os.path.join(out, "gaussians.ply"), *tokens)
    pred = {"scene": name, "joint_set": "smpl24", "cameras": cameras,
            "persons": [{"id": p["id"], "joints3d": np.asarray(p["joints"]).tolist(), "smpl": p["smpl"]}
                        for p in persons],
            "view_instances": view_instances}
    with open(os.path.join(out, "predictions.json"), "w") as f:
        json.dump(pred, f)


def write_bundle(out, name, cameras, persons):
    """A ground-truth bundle as mvhr eval reads it: scene.json, gt/cameras.json, gt/persons.json (persons: [{"id",
    "joints"[, "smpl"]}])."""
    os.makedirs(os.path.join(out, "gt"), exist_ok=True)
    with open(os.path.join(out, "scene.json"), "w") as f:
        json.dump({"name": name, "views": [c["name"] for c in cameras]}, f)
    with open(os.path.join(out, "gt", "cameras.json"), "w") as f:
        json.dump({"cameras": cameras}, f)
    with open(os.path.join(out, "gt", "persons.json"), "w") as f:
        json.dump({"joint_set": "smpl24", "persons": [
            dict({"id": p["id"], "joints3d": np.asarray(p["joints"]).tolist()}, **({"smpl": p["smpl"]} if "smpl" in p
                                                                                   else {}))
            for p in persons]}, f)
