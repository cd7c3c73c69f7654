"""
Headless Chromium (Debian's `chromium` package) for screenshots of the page, without rclpy.

Used by the demo's artefacts and the viewer tests. Chromium renders WebGL in software
(SwiftShader), slowly: viser's scene fades in over its first frames.

- `screenshot_virtual`: Chromium's own --screenshot after --virtual-time-budget ms of
  virtual time (animations complete without waiting); for a page whose scene is still
  while it loads (the tests).
- `screenshot`: over the DevTools protocol (loopback port, its websocket), after `wait_s`
  s of real time; for a page fed by a live stream, which never lets virtual time run out
  (the demo). The browser is ended by its pid either way.
"""
from __future__ import annotations

import base64
import json
from pathlib import Path
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.request

from websockets.sync.client import connect


def chromium() -> str | None:
    """Path of the chromium executable, or None when it is not installed."""
    return shutil.which('chromium') or shutil.which('chromium-browser')


def screenshot_virtual(url: str, out: Path, width: int = 1280, height: int = 800,
                       budget_ms: int = 8000,
                       timeout_s: float = 180.0) -> Path:
    """Chromium's --screenshot of `url` after `budget_ms` of virtual time (see the module doc)."""
    exe = chromium()
    if exe is None:
        raise FileNotFoundError('chromium is not installed (./snake setup installs it with apt)')
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix='snake-chromium-') as profile:
        subprocess.run([exe, '--headless=new', '--no-sandbox', '--use-angle=swiftshader',
                        '--enable-unsafe-swiftshader', f'--virtual-time-budget={budget_ms}',
                        f'--window-size={width},{height}', '--hide-scrollbars',
                        f'--user-data-dir={profile}', f'--screenshot={out}', url],
                       check=True, timeout=timeout_s, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _page_socket(port: int, deadline: float) -> str:
    """Return the DevTools websocket URL of the first page target."""
    while True:
        try:
            with urllib.request.urlopen(f'http://127.0.0.1:{port}/json/list', timeout=2.0) as r:
                pages = [t for t in json.load(r) if t.get('type') == 'page']
            if pages:
                return pages[0]['webSocketDebuggerUrl']
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise TimeoutError('chromium did not open its DevTools endpoint')
        time.sleep(0.2)


def screenshot(url: str, out: Path, width: int = 1280, height: int = 800, wait_s: float = 45.0,
               timeout_s: float = 180.0) -> Path:
    """
    Load `url` in headless Chromium, wait `wait_s` s and save a width x height PNG at `out`.

    Raises FileNotFoundError without chromium, TimeoutError if it does not answer.
    """
    exe = chromium()
    if exe is None:
        raise FileNotFoundError('chromium is not installed (./snake setup installs it with apt)')
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    port = _free_port()
    deadline = time.monotonic() + timeout_s
    with tempfile.TemporaryDirectory(prefix='snake-chromium-') as profile:
        proc = subprocess.Popen(
            [exe, '--headless=new', '--no-sandbox', '--use-angle=swiftshader',
             '--enable-unsafe-swiftshader',
             f'--window-size={width},{height}', '--hide-scrollbars', '--no-first-run',
             f'--user-data-dir={profile}', '--remote-debugging-address=127.0.0.1',
             f'--remote-debugging-port={port}', 'about:blank'],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            ws_url = _page_socket(port, deadline)
            with connect(ws_url, max_size=64 << 20, open_timeout=30.0) as ws:
                def call(n: int, method: str, params: dict) -> dict:
                    ws.send(json.dumps({'id': n, 'method': method, 'params': params}))
                    while True:
                        reply = json.loads(ws.recv(timeout=max(1.0, deadline - time.monotonic())))
                        if reply.get('id') == n:
                            return reply
                # the viewport itself width x height (the window includes no chrome in headless,
                # but its default viewport differs), then the page loaded afresh at that size
                call(1, 'Emulation.setDeviceMetricsOverride',
                     {'width': width, 'height': height, 'deviceScaleFactor': 1, 'mobile': False})
                call(2, 'Page.navigate', {'url': url})
                time.sleep(wait_s)
                reply = call(3, 'Page.captureScreenshot', {'format': 'png'})
            if 'result' not in reply:
                raise RuntimeError(f'chromium could not take the screenshot: {reply.get("error")}')
            out.write_bytes(base64.b64decode(reply['result']['data']))
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    return out
