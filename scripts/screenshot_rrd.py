"""Screenshot a rerun recording as a person sees it: rerun's web viewer in headless Chromium.

Serves RECORDING with `rerun --web-viewer` on loopback, opens the viewer's page in headless Chromium
(Debian's `chromium`; software WebGL), waits WAIT seconds of real time for the wasm viewer to load and
play the recording to its end, and saves the page as a PNG through Chrome's DevTools protocol.

    python scripts/screenshot_rrd.py outputs/demo/rollout.rrd docs/viewer-rollout.png [--wait 90] [--size 1600x1000]
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import itertools
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import websockets

HOST = "127.0.0.1"


def viewer_url(process: subprocess.Popen, timeout: float = 60.0) -> str:
    """The web viewer's address with the recording's stream in it, from what `rerun --web-viewer` prints
    ("... connect at http://HOST:PORT?url=rerun%2Bhttp..."), pointed at HOST rather than localhost.
    `process.stdout` must be an unbuffered byte pipe (bufsize=0): a buffered reader can hold lines that
    `select` no longer sees."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0 and select.select([process.stdout], [], [], left)[0]:
        line = process.stdout.readline().decode(errors="replace")
        if not line:  # rerun exited
            break
        if match := re.search(r"https?://\S+\?url=\S+", line):
            return match.group(0).replace("localhost", HOST)
    raise SystemExit(f"rerun printed no viewer address within {timeout:.0f} s")


def page_socket(port: int, timeout: float = 30.0) -> str:
    """The DevTools websocket of Chromium's first page."""
    began = time.monotonic()
    while time.monotonic() - began < timeout:
        try:
            with urllib.request.urlopen(f"http://{HOST}:{port}/json") as reply:
                pages = [t for t in json.load(reply) if t["type"] == "page"]
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
        except OSError:
            pass
        time.sleep(0.5)
    raise SystemExit(f"Chromium's DevTools did not answer on port {port} within {timeout:.0f} s")


async def capture(socket: str, url: str, wait: float, out: Path) -> None:
    async with websockets.connect(socket, max_size=2**28) as ws:
        calls = itertools.count(1)

        async def call(method: str, **params) -> dict:
            ident = next(calls)
            await ws.send(json.dumps({"id": ident, "method": method, "params": params}))
            while True:
                reply = json.loads(await ws.recv())
                if reply.get("id") == ident:
                    if "error" in reply:
                        raise SystemExit(f"DevTools {method}: {reply['error']}")
                    return reply["result"]

        await call("Page.navigate", url=url)
        await asyncio.sleep(wait)
        shot = await call("Page.captureScreenshot", format="png")
        out.write_bytes(base64.b64decode(shot["data"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("recording", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--wait", type=float, default=90.0, help="seconds of real time for the viewer to load")
    parser.add_argument("--size", default="1600x1000", help="window size WIDTHxHEIGHT")
    parser.add_argument("--chromium", default="chromium")
    parser.add_argument("--ports", default="9090,9876,9222", help="web viewer, rerun gRPC and DevTools ports")
    args = parser.parse_args()
    if not args.recording.is_file():
        raise SystemExit(f"no recording at {args.recording}")
    if not shutil.which(args.chromium):
        raise SystemExit(f"{args.chromium!r} not found (Debian: apt-get install chromium)")
    if not re.fullmatch(r"\d+x\d+", args.size):
        raise SystemExit(f"--size {args.size!r}: expected WIDTHxHEIGHT, e.g. 1600x1000")
    if not re.fullmatch(r"\d+,\d+,\d+", args.ports):
        raise SystemExit(f"--ports {args.ports!r}: expected three ports WEB,GRPC,DEVTOOLS, e.g. 9090,9876,9222")
    web, grpc, devtools = (int(p) for p in args.ports.split(","))
    rerun = Path(sys.executable).with_name("rerun")
    server = subprocess.Popen([str(rerun), "--web-viewer", "--bind", HOST, "--web-viewer-port", str(web),
                               "--port", str(grpc), str(args.recording)],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, bufsize=0, start_new_session=True)
    browser = None
    try:
        url = viewer_url(server)
        browser = subprocess.Popen([args.chromium, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                                    "--enable-unsafe-swiftshader", f"--remote-debugging-port={devtools}",
                                    f"--window-size={args.size.replace('x', ',')}", "about:blank"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        asyncio.run(capture(page_socket(devtools), url, args.wait, args.out))
        print(f"{args.out}: {url} after {args.wait:.0f} s")
    finally:
        for process in (browser, server):  # each in its own session: `rerun` and Chromium start children
            if process is not None:
                os.killpg(process.pid, signal.SIGTERM)
                process.wait(timeout=10)


if __name__ == "__main__":
    main()
