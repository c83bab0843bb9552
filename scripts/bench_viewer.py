#!/usr/bin/env python3
"""The viewer's page at scale: a generated scene folder with V views (each with an overlay) and N Gaussians, P
persons, made into a page by `mvhr view`, then opened R times in headless Chromium. Prints JSON: the page's size and,
per load, the time from navigation to the first frame drawn (the page's own performance.now() when it is ready) and
the wall time of the WebDriver navigation plus that wait.

    /usr/bin/python3 scripts/bench_viewer.py [--mvhr build/mvhr] [--views 32] [--gaussians 50000] [--persons 4]
        [--reps 3] [--out FILE.json]

The overlays are textured noise, harder to compress than real overlays (about 17 kB each at 384 px on the demo
set). Needs chromium and chromium-driver, numpy and cv2 (bash scripts/install-deps.sh).
"""
import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import browser  # noqa: E402
import viewer_scene as vs  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mvhr", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "build", "mvhr"))
    ap.add_argument("--views", type=int, default=32)
    ap.add_argument("--gaussians", type=int, default=50000)
    ap.add_argument("--persons", type=int, default=4)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--overlay", type=int, default=512, help="overlay PNG side written per view (px)")
    ap.add_argument("--out", help="also write the JSON here")
    ap.add_argument("--keep", help="keep the scene folder and page here")
    a = ap.parse_args()
    tmp = a.keep or tempfile.mkdtemp(prefix="mvhr-bench-viewer-")
    os.makedirs(tmp, exist_ok=True)
    try:
        body = vs.make_body(a.mvhr, tmp)
        persons = []
        for k in range(a.persons):
            ang = 2 * math.pi * k / max(1, a.persons)
            p = vs.pose_person(a.mvhr, body, tmp, [1.2 * math.cos(ang), 0.0, 1.2 * math.sin(ang)], "p%d" % k)
            p["id"] = k + 1
            persons.append(p)
        cams = []
        for v in range(a.views):  # a ring of cameras around the people, at two heights
            ang = 2 * math.pi * v / a.views
            cams.append(vs.look_at("cam%02d" % v, [4.5 * math.cos(ang), -0.4 - 0.6 * (v % 2), 4.5 * math.sin(ang)],
                                   [0, 0, 0], a.overlay, a.overlay, a.overlay * 0.9))
        rng = np.random.default_rng(0)
        n = a.gaussians
        xyz = np.stack([rng.uniform(-3, 3, n), rng.uniform(-1.5, 1.2, n), rng.uniform(-3, 3, n)], 1)
        rgb = rng.uniform(0, 1, (n, 3))
        h = rng.uniform(0, 1, n)
        inst = rng.integers(0, a.persons + 1, n)
        found = {c["name"]: [p["id"] for p in persons] for c in cams}
        pred = os.path.join(tmp, "scene")
        t0 = time.time()
        vs.write_scene(pred, "bench_scene", cams, persons, (xyz, rgb, h, inst), found)
        # Overlays with texture (smooth structure plus pixel noise), harder for JPEG than the renders mvhr writes.
        for c in cams:
            base = cv2.resize(rng.uniform(0, 255, (24, 24, 3)).astype(np.float32), (c["width"], c["height"]),
                              interpolation=cv2.INTER_CUBIC)
            img = np.clip(base + rng.normal(0, 6, base.shape), 0, 255).astype(np.uint8)
            cv2.imwrite(os.path.join(pred, "overlays", c["name"] + ".png"), img)
        made = time.time() - t0
        page = os.path.join(tmp, "viewer.html")
        t0 = time.time()
        vs.run([a.mvhr, "view", pred, "--out", page])
        view_s = time.time() - t0
        loads = []
        with browser.Browser(1280, 800) as b:
            for _ in range(a.reps):
                b.open("about:blank")
                t0 = time.time()
                b.open("file://" + page)
                b.wait_for("return window.mvhrViewer && window.mvhrViewer.ready", timeout=120)
                wall = time.time() - t0
                errors = b.run("return window.mvhrErrors")
                if errors:
                    raise SystemExit("the page raised: %s" % errors)
                loads.append({"ready_ms": b.run("return window.mvhrViewer.loadMs"), "wall_s": wall})
        result = {"views": a.views, "gaussians": n, "persons": a.persons, "page_bytes": os.path.getsize(page),
                  "mvhr_view_s": view_s, "scene_written_s": made, "loads": loads,
                  "ready_ms_median": float(np.median([x["ready_ms"] for x in loads])),
                  "wall_s_median": float(np.median([x["wall_s"] for x in loads]))}
        text = json.dumps(result, indent=1)
        print(text)
        if a.out:
            with open(a.out, "w") as f:
                f.write(text + "\n")
    finally:
        if not a.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
