"""A small W3C WebDriver client for Debian's headless Chromium (packages chromium and chromium-driver), in the
standard library only: the viewer's browser test and scripts/bench_viewer.py drive pages with it.

    with Browser(width=1000, height=720) as b:
        b.open("file:///tmp/page.html")
        b.wait_for("return window.mvhrViewer && window.mvhrViewer.ready")
        png = b.screenshot()          # PNG bytes of the viewport
        b.click_at(120, 200)          # a real pointer click at viewport pixel (x, y)
        b.drag(300, 300, 480, 300)    # a left-button drag
        logs = b.console()            # the browser's console entries (level, message)
"""
import base64
import json
import os
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.error
import urllib.request

INSTALL_HINT = ("headless Chromium and its WebDriver are needed (Debian packages chromium and chromium-driver: "
                "bash scripts/install-deps.sh)")


class BrowserError(RuntimeError):
    pass


def find_tools():
    """The chromium and chromedriver executables; raises BrowserError naming the install command when missing."""
    chromium = os.environ.get("MVHR_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    driver = os.environ.get("MVHR_CHROMEDRIVER") or shutil.which("chromedriver")
    if not chromium or not driver:
        missing = [n for n, p in (("chromium", chromium), ("chromedriver", driver)) if not p]
        raise BrowserError(" and ".join(missing) + " not found: " + INSTALL_HINT)
    return chromium, driver


def _free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Browser:
    # The flags a closed, GPU-less machine needs: software WebGL (SwiftShader), no sandbox as root, and no
    # background connections (they are refused here, many at a time).
    FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
             "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", "--disable-dev-shm-usage", "--hide-scrollbars", "--force-device-scale-factor=1"]

    def __init__(self, width=1000, height=720, timeout=60):
        self.chromium, self.driver = find_tools()
        self.width, self.height, self.timeout = width, height, timeout
        self.profile = tempfile.mkdtemp(prefix="mvhr-chromium-")
        self.port = _free_port()
        self.proc = subprocess.Popen([self.driver, "--port=%d" % self.port], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        self.base = "http://127.0.0.1:%d" % self.port
        deadline = time.time() + 20
        while True:
            try:
                self._call("GET", "/status")
                break
            except (urllib.error.URLError, ConnectionError, OSError):
                if time.time() > deadline or self.proc.poll() is not None:
                    self.close()
                    raise BrowserError("chromedriver did not start (%s)" % self.driver)
                time.sleep(0.05)
        caps = {"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:loggingPrefs": {"browser": "ALL"},
            "goog:chromeOptions": {"binary": self.chromium, "args": self.FLAGS + [
                "--window-size=%d,%d" % (width, height), "--user-data-dir=" + self.profile]}}}}
        try:
            self.session = self._call("POST", "/session", caps)["sessionId"]
        except Exception:
            self.close()
            raise
        self.sid = "/session/" + self.session

    def _call(self, method, path, body=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as f:
                return json.loads(f.read())["value"]
        except urllib.error.HTTPError as e:
            detail = e.read().decode(errors="replace")
            raise BrowserError("WebDriver %s %s: %s" % (method, path, detail[:2000]))

    def open(self, url):
        self._call("POST", self.sid + "/url", {"url": url})

    def run(self, script, *args):
        """Runs `script` (a function body; arguments as `arguments[i]`) in the page and returns its value."""
        return self._call("POST", self.sid + "/execute/sync", {"script": script, "args": list(args)})

    def wait_for(self, script, timeout=30):
        deadline = time.time() + timeout
        while True:
            value = self.run(script)
            if value:
                return value
            if time.time() > deadline:
                raise BrowserError("timed out after %g s waiting for: %s" % (timeout, script))
            time.sleep(0.05)

    def screenshot(self):
        return base64.b64decode(self._call("GET", self.sid + "/screenshot"))

    def element(self, css):
        v = self._call("POST", self.sid + "/element", {"using": "css selector", "value": css})
        return next(iter(v.values()))

    def click(self, css):
        self._call("POST", self.sid + "/element/%s/click" % self.element(css), {})

    def select(self, css, value):
        """Chooses the option of <select> `css` whose value is `value`, by clicking it as a user would."""
        self.click(css + " option[value='%s']" % value)

    def click_at(self, x, y):
        """A mouse click at viewport pixel (x, y): pointer down and up at the same place."""
        actions = {"actions": [{"type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"}, "actions": [
            {"type": "pointerMove", "duration": 0, "origin": "viewport", "x": int(x), "y": int(y)},
            {"type": "pointerDown", "button": 0}, {"type": "pause", "duration": 30},
            {"type": "pointerUp", "button": 0}]}]}
        self._call("POST", self.sid + "/actions", actions)
        self._call("DELETE", self.sid + "/actions")

    def drag(self, x0, y0, x1, y1, ms=200):
        """A left-button drag from viewport pixel (x0, y0) to (x1, y1) over `ms` milliseconds."""
        actions = {"actions": [{"type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"}, "actions": [
            {"type": "pointerMove", "duration": 0, "origin": "viewport", "x": int(x0), "y": int(y0)},
            {"type": "pointerDown", "button": 0},
            {"type": "pointerMove", "duration": int(ms), "origin": "viewport", "x": int(x1), "y": int(y1)},
            {"type": "pointerUp", "button": 0}]}]}
        self._call("POST", self.sid + "/actions", actions)
        self._call("DELETE", self.sid + "/actions")

    def console(self):
        """The browser console's entries since the last call: [{level, message, source}]."""
        return self._call("POST", self.sid + "/se/log", {"type": "browser"})

    def close(self):
        try:
            if getattr(self, "sid", None):
                self._call("DELETE", self.sid)
        except Exception:
            pass
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
