"""The page `mvhr view` writes, rendered in headless Chromium and checked by value: each person's mesh is drawn in
its id's colour where its joints project through a camera, layers and colour modes change the pixels they should,
a click on a body shows its id, the views it was found in and its error against the ground truth, the scene picker
switches scenes, and the page raises no script error. Needs Debian's chromium and chromium-driver
(bash scripts/install-deps.sh): without them the test fails and says so.

Run by ctest (browser.viewer) with MVHR_BINARY and MVHR_SOURCE_DIR set; or by hand:
    MVHR_BINARY=build/mvhr /usr/bin/python3 tests/browser/viewer_browser_test.py
"""
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import unittest

import cv2
import numpy as np

SOURCE = os.environ.get("MVHR_SOURCE_DIR") or os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(SOURCE, "scripts"))
import browser  # noqa: E402
import viewer_scene as vs  # noqa: E402

MVHR = os.environ.get("MVHR_BINARY") or os.path.join(SOURCE, "build", "mvhr")
BACKGROUND = np.array([0x1b, 0x1d, 0x22], float)
WINDOW = (1000, 700)
PATCH_RGB = (0.9, 0.15, 0.85)
INTERIOR_JOINTS = [0, 3, 6, 9, 15]  # pelvis, spine 1-3, head: inside the body from any side


def rgb_at(img, x, y):
    """The median colour (RGB) of the 3x3 pixels around viewport pixel (x, y)."""
    x, y = int(round(x)), int(round(y))
    patch = img[y - 1:y + 2, x - 1:x + 2].reshape(-1, 3)[:, ::-1].astype(float)
    return np.median(patch, axis=0)


def chroma(c):
    c = np.asarray(c, float)
    return c / max(c.sum(), 1e-9)


class ViewerInChromium(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        try:
            browser.find_tools()
        except browser.BrowserError as e:
            raise AssertionError(str(e))
        if not os.path.exists(MVHR):
            raise AssertionError("no mvhr binary at %s (set MVHR_BINARY)" % MVHR)
        cls.tmp = tempfile.mkdtemp(prefix="mvhr-viewer-test-")
        body = vs.make_body(MVHR, cls.tmp)
        p1 = vs.pose_person(MVHR, body, cls.tmp, [-0.5, 0.0, 3.5], "a")
        p2 = vs.pose_person(MVHR, body, cls.tmp, [0.55, 0.0, 3.6], "b")
        p1.update(id=1)
        p2.update(id=2)
        target = [0.0, 0.0, 3.5]
        # Principal points off the image centre, so that the page's projection must use them.
        cams = [vs.look_at("cam00", [0.0, -0.1, 0.0], target, 320, 240, 300.0, 140.0, 135.0),
                vs.look_at("cam01", [2.2, -0.3, 1.4], target, 320, 240, 280.0, 175.0, 110.0),
                vs.look_at("cam02", [-2.4, -0.2, 1.2], target, 320, 240, 280.0, 150.0, 120.0)]
        # Tokens: a floor, and a dense patch labelled person 2 between the two bodies, further back.
        rng = np.random.default_rng(7)
        floor = np.stack([rng.uniform(-2, 2, 1500), np.full(1500, 1.2), rng.uniform(2, 5.5, 1500)], 1)
        gx, gy = np.meshgrid(np.linspace(-0.12, 0.12, 25), np.linspace(-0.12, 0.12, 25))
        patch = np.stack([gx.ravel() + 0.02, gy.ravel() - 0.2, np.full(gx.size, 5.0)], 1)
        xyz = np.concatenate([floor, patch])
        rgb = np.concatenate([np.tile([0.6, 0.6, 0.55], (len(floor), 1)), np.tile(PATCH_RGB, (len(patch), 1))])
        h = np.concatenate([np.zeros(len(floor)), np.ones(len(patch))])
        inst = np.concatenate([np.zeros(len(floor)), np.full(len(patch), 2)])
        found = {"cam00": [1, 2], "cam01": [2], "cam02": [1, 2]}
        cls.pred = os.path.join(cls.tmp, "pred", "scene_a")
        vs.write_scene(cls.pred, "scene_a", cams, [p1, p2], (xyz, rgb, h, inst), found)
        cls.cams, cls.persons, cls.patch_centre = cams, [p1, p2], patch.mean(0)
        # The truth: the same scene in another frame (a similarity whose rotation tilts the up direction), person 1
        # shifted by 5 cm.
        s, axis, ang = 1.3, np.array([1.0, 0.3, 0.2]) / np.linalg.norm([1.0, 0.3, 0.2]), 0.6
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        Rs = np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K
        ts = np.array([0.3, -0.1, 0.8])
        cls.Rs = Rs
        gt_persons = [{"id": 5, "joints": (s * p1["joints"] @ Rs.T + ts) + [0.05, 0, 0]},
                      {"id": 6, "joints": s * p2["joints"] @ Rs.T + ts}]
        cls.gt = os.path.join(cls.tmp, "gt", "scene_a")
        vs.write_bundle(cls.gt, "scene_a", [vs.moved_camera(c, s, Rs, ts) for c in cams], gt_persons)
        # The truth in the predictions' own frame, with the bodies' SMPL parameters: its meshes are the predicted ones.
        cls.gt_same = os.path.join(cls.tmp, "gt_same", "scene_a")
        vs.write_bundle(cls.gt_same, "scene_a", cams, [dict(p1, id=5), dict(p2, id=6)])
        # A second scene (for the picker): the first one's files under another name.
        second = os.path.join(cls.tmp, "pred", "scene_b")
        shutil.copytree(cls.pred, second)
        with open(os.path.join(second, "predictions.json")) as f:
            d = json.load(f)
        d["scene"] = "scene_b"
        d["persons"] = d["persons"][:1]
        with open(os.path.join(second, "predictions.json"), "w") as f:
            json.dump(d, f)
        cls.page = os.path.join(cls.tmp, "one.html")
        vs.run([MVHR, "view", cls.pred, "--gt", cls.gt, "--out", cls.page])
        cls.page_meshes = os.path.join(cls.tmp, "meshes.html")
        vs.run([MVHR, "view", cls.pred, "--gt", cls.gt_same, "--model", body, "--out", cls.page_meshes])
        cls.page_all = os.path.join(cls.tmp, "all.html")
        vs.run([MVHR, "view", os.path.join(cls.tmp, "pred"), "--out", cls.page_all])
        cls.b = browser.Browser(*WINDOW)

    def tearDown(self):  # after every test: no script error in the page, no error in the console
        self.assertEqual(self.b.run("return window.mvhrErrors || []"), [])
        self.assertEqual([e for e in self.b.console() if e.get("level") == "SEVERE"], [])

    @classmethod
    def tearDownClass(cls):
        if getattr(cls, "b", None):
            cls.b.close()
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def load(self, page, hash_=""):
        self.b.open("about:blank")  # a new hash on the page already shown would not load it again
        self.b.open("file://" + page + "#" + hash_)
        self.b.wait_for("return window.mvhrViewer && window.mvhrViewer.ready")
        self.assertEqual(self.b.run("return window.mvhrErrors"), [])
        rect = self.b.run("var r = document.querySelector('#main canvas').getBoundingClientRect();"
                          "return [r.left, r.top, r.width, r.height];")
        return rect

    def shot(self):
        return cv2.imdecode(np.frombuffer(self.b.screenshot(), np.uint8), cv2.IMREAD_COLOR)

    def to_canvas(self, rect, cam, points):
        """Viewport pixels of `points` seen through `cam`, the image fitted inside the canvas as the page does."""
        left, top, w, h = rect
        k = min(w / cam["width"], h / cam["height"])
        uv = vs.project(cam, points)
        return np.stack([left + uv[:, 0] * k + (w - cam["width"] * k) / 2,
                         top + uv[:, 1] * k + (h - cam["height"] * k) / 2], 1)

    def palette(self):
        return self.b.run("return JSON.parse(document.getElementById('mvhr-data').textContent).palette")

    def nearest_id(self, colour, palette):
        """The id (0..7, the palette repeats) whose colour is nearest in chromaticity."""
        return min(range(len(palette)), key=lambda i: np.abs(chroma(colour) - chroma(palette[i])).sum())

    def test_meshes_are_drawn_in_their_colours_where_their_joints_project(self):
        for view in ("cam00", "cam01", "cam02"):
            cam = next(c for c in self.cams if c["name"] == view)
            rect = self.load(self.page, "view=%s&layers=meshes" % view)
            img, palette = self.shot(), self.palette()
            for p in self.persons:
                for xy in self.to_canvas(rect, cam, p["joints"][INTERIOR_JOINTS]):
                    c = rgb_at(img, *xy)
                    self.assertGreater(np.abs(c - BACKGROUND).sum(), 60, "%s: no body at %s" % (view, xy))
                    self.assertEqual(self.nearest_id(c, palette), p["id"] % len(palette),
                                     "%s: person %d's joint at %s shows %s" % (view, p["id"], xy, c))
                # Above the head (image up: the body's -y) lies the background: the body is not upside down.
                above = p["joints"][15] + np.array([0.0, -0.35, 0.0])
                xy = self.to_canvas(rect, cam, above[None])[0]
                self.assertLess(np.abs(rgb_at(img, *xy) - BACKGROUND).sum(), 12, "%s: body above its head" % view)
            # The meshes layer off: the same pixels show the background.
            self.b.click("#layer-meshes")
            off = self.shot()
            for p in self.persons:
                for xy in self.to_canvas(rect, cam, p["joints"][INTERIOR_JOINTS]):
                    self.assertLess(np.abs(rgb_at(off, *xy) - BACKGROUND).sum(), 12, "%s: mesh still drawn" % view)
            # Nothing but the bodies changed: the pixels that differ are all of a body's colour before.
            l, t, w, h = (int(v) for v in rect)
            changed = np.abs(img[t:t + h, l:l + w].astype(int) - off[t:t + h, l:l + w].astype(int)).sum(2) > 30
            self.assertGreater(changed.sum(), 500)
            self.assertTrue(np.all(np.abs(off[t:t + h, l:l + w][changed].astype(float) - BACKGROUND[::-1]).sum(1) < 12))

    def test_true_meshes_lie_under_the_joints(self):
        cam = self.cams[1]
        rect = self.load(self.page_meshes, "view=cam01&layers=gt-meshes")
        img = self.shot()
        off_rect = self.load(self.page_meshes, "view=cam01&layers=")
        off = self.shot()
        self.assertEqual(rect, off_rect)
        for p in self.persons:
            for xy in self.to_canvas(rect, cam, p["joints"][INTERIOR_JOINTS]):
                c, b = rgb_at(img, *xy), rgb_at(off, *xy)
                self.assertLess(np.abs(b - BACKGROUND).sum(), 12)
                self.assertGreater(c.min() - b.max(), 40, "a translucent white body at %s: %s" % (xy, c))
                self.assertLess(np.ptp(c), 12, "grey, not a person colour: %s" % c)

    def test_token_colour_modes(self):
        cam = self.cams[0]
        expected = {"rgb": np.array(PATCH_RGB) * 255, "instance": None, "h": np.array([0.85, 0.30, 0.10]) * 255}
        for mode in ("rgb", "instance", "h"):
            rect = self.load(self.page, "view=cam00&layers=tokens&colour=" + mode)
            xy = self.to_canvas(rect, cam, self.patch_centre[None])[0]
            c = rgb_at(self.shot(), *xy)
            want = np.array(self.palette()[2], float) if mode == "instance" else expected[mode]
            self.assertLess(np.abs(c - want).max(), 10, "colour by %s: %s, expected %s" % (mode, c, want))
        # Switched in the page by its control, as a user does.
        rect = self.load(self.page, "view=cam00&layers=tokens&colour=rgb")
        self.b.select("#colour", "instance")
        xy = self.to_canvas(rect, cam, self.patch_centre[None])[0]
        self.assertLess(np.abs(rgb_at(self.shot(), *xy) - np.array(self.palette()[2], float)).max(), 10)

    def test_cameras_layers(self):
        def count(img, rgb):  # pixels of that colour on the canvas (the legend beside it has both colours)
            l, t, w, h = (int(v) for v in rect)
            c = img[t:t + h, l:l + w, ::-1].astype(int)
            return int((np.abs(c - np.array(rgb)).sum(2) < 40).sum())
        rect = self.load(self.page, "view=overview&layers=cameras")
        img = self.shot()
        self.assertGreater(count(img, [0xff, 0xc6, 0x40]), 100, "estimated cameras drawn")
        self.assertLess(count(img, [0x40, 0xd8, 0xff]), 20)
        rect = self.load(self.page, "view=overview&layers=gt-cameras")
        img = self.shot()
        self.assertGreater(count(img, [0x40, 0xd8, 0xff]), 100, "true cameras drawn")
        self.assertLess(count(img, [0xff, 0xc6, 0x40]), 20)

    def test_predicted_and_true_lie_together_in_the_true_frame(self):
        """The scene's truth is the prediction under a similarity, person 2 exactly: the page moves the predictions
        into the true frame, so the estimated cameras cover the true cameras' pixels and person 2's true joints lie
        where its predicted joints project."""
        def mask(img, rgb, rect):
            l, t, w, h = (int(v) for v in rect)
            return np.abs(img[t:t + h, l:l + w, ::-1].astype(int) - np.array(rgb)).sum(2) < 60
        rect = self.load(self.page, "view=overview&layers=cameras")
        est = mask(self.shot(), [0xff, 0xc6, 0x40], rect)
        self.load(self.page, "view=overview&layers=gt-cameras")
        true = mask(self.shot(), [0x40, 0xd8, 0xff], rect)
        iou = (est & true).sum() / max(1, (est | true).sum())
        self.assertGreater(iou, 0.6, "estimated and true frusta on the same pixels (IoU %.2f)" % iou)
        cam = self.cams[0]
        rect = self.load(self.page, "view=cam00&layers=gt-joints")
        img = self.shot()
        for xy in self.to_canvas(rect, cam, self.persons[1]["joints"]):
            x, y = int(round(xy[0])), int(round(xy[1]))
            patch = img[y - 2:y + 3, x - 2:x + 3].astype(int)
            self.assertGreater(patch.min(2).max(), 200, "a white true joint at %s" % xy)

    def test_dragging_turns_about_the_scenes_up(self):
        """A sideways drag orbits about the true frame's up direction (tilted here), keeping it up on screen."""
        self.load(self.page, "view=overview&layers=meshes")
        up = np.array(self.b.run("var u = window.mvhrViewer.home().up; return [u.x, u.y, u.z];"))
        before = np.array(self.b.run("var p = window.mvhrViewer.camera.position; return [p.x, p.y, p.z];"))
        self.b.drag(300, 300, 480, 300)
        after = np.array(self.b.run("var p = window.mvhrViewer.camera.position; return [p.x, p.y, p.z];"))
        cam_up = np.array(self.b.run("var e = window.mvhrViewer.camera.matrixWorld.elements; "
                                     "return [e[4], e[5], e[6]];"))
        self.assertGreater(np.linalg.norm(after - before), 0.1, "the drag moved the camera")
        self.assertLess(abs(np.dot(after - before, up)) / np.linalg.norm(after - before), 0.15,
                        "the camera moved about the up axis, not along it")
        self.assertGreater(np.dot(cam_up / np.linalg.norm(cam_up), up), 0.9, "the scene's up stays up on screen")

    def test_click_shows_the_person(self):
        cam = self.cams[0]
        rect = self.load(self.page, "view=cam00&layers=meshes")
        for p, views, ca in ((self.persons[1], "cam00, cam01, cam02", "CA-MPJPE 0.0 mm"),
                             (self.persons[0], "cam00, cam02", "CA-MPJPE 50.0 mm")):
            xy = self.to_canvas(rect, cam, p["joints"][[3]])[0]
            self.b.click_at(*xy)
            info = self.b.run("return document.getElementById('info').textContent")
            self.assertIn("person %d" % p["id"], info)
            self.assertIn("found in %d of 3 views: %s" % (len(views.split(", ")), views), info)
            self.assertIn("true person %d" % (p["id"] + 4), info)
            self.assertIn(ca, info)
            self.assertEqual(self.b.run("return window.mvhrViewer.state().selected"), p["id"])
        # A click on the background clears it.
        self.b.click_at(rect[0] + 5, rect[1] + 5)
        self.assertEqual(self.b.run("return window.mvhrViewer.state().selected"), None)

    def test_scene_picker_and_reset(self):
        self.load(self.page_all, "")
        names = self.b.run("return Array.from(document.querySelectorAll('#scene option')).map(o => o.textContent)")
        self.assertEqual(names, ["scene_a", "scene_b"])
        self.b.select("#scene", "1")
        self.assertIn("scene_b", self.b.run("return document.getElementById('summary').textContent"))
        self.assertIn("1 persons", self.b.run("return document.getElementById('summary').textContent"))
        self.assertEqual(self.b.run("return window.mvhrViewer.state().scene"), "scene_b")
        # Reset view brings back the same picture after the camera was moved by a drag.
        before = self.shot()
        self.b.drag(300, 300, 420, 340)
        moved = self.shot()
        self.assertFalse(np.array_equal(before, moved), "the drag orbits the view")
        self.b.click("#reset")
        self.assertLess(np.abs(self.shot().astype(int) - before.astype(int)).mean(), 0.5)

    def test_a_malformed_link_is_ignored(self):
        self.load(self.page, "view=%E0&layers=meshes&colour=%ZZ")
        self.assertEqual(self.b.run("return window.mvhrViewer.state().view"), "overview")


if __name__ == "__main__":
    unittest.main(verbosity=2)
