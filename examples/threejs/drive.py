"""Render a shadowproof export with three.js in headless Chromium and write what
``shadowproof score`` reads.

    npm install --prefix examples/threejs three@0.187.0
    shadowproof export --scene contact_box -o exported/
    python examples/threejs/drive.py exported/ --light 0 -o rendered/
    shadowproof score --export-dir exported/ --shadowed rendered/on.exr \\
        --unshadowed rendered/off.exr --coverage alpha --light 0 --name threejs

Needs ``pip install playwright`` (Python) and a Chromium; Debian's ``/usr/bin/chromium`` is
used as it is (no ``playwright install``), WebGL through SwiftShader.

The page (``index.html`` + ``render.mjs``) loads the glTF with three.js' GLTFLoader, renders
from ``gltf.cameras[0]`` at camera.json's ``[W, H]`` with light ``K`` alone (no ambient, no
other light), once with its shadow and once without, into float render targets (linear
radiance, alpha 0 where nothing is drawn). This driver serves the page and the export over
``http://127.0.0.1`` (``file://`` blocks module imports), flips three.js' bottom-row-first
read-back to row 0 on top and writes ``on.exr`` and ``off.exr`` (float32 RGBA) and
``render.json`` (three.js' revision, the GPU string, the shadow camera three.js' defaults
give and the one used, and how many caster vertices each sees).
"""

from __future__ import annotations

import argparse
import base64
import functools
import http.server
import json
import threading
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

HERE = Path(__file__).resolve().parent

#: Debian's Chromium, driven as it is installed; WebGL on the CPU through SwiftShader.
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

#: three.js' own shadow defaults (DirectionalLightShadow and friends) except the map size,
#: 512 by default: 2048 is the size the issue's figures use.
DEFAULT_MAP_SIZE = 2048

#: SwiftShader renders on the CPU: a 640 x 480 pair with a 2048 map takes seconds; loading,
#: compiling and rendering get this long before the run is called stuck.
RENDER_TIMEOUT_MS = 300_000

#: Mount point of the export folder on the page's server.
EXPORT_URL = "/export/"


class ExportAndPageHandler(http.server.SimpleHTTPRequestHandler):
    """Serves this folder, and the export folder under ``/export/``; logs nothing."""

    def __init__(self, *args, export_dir: Path, **kwargs):
        self.export_dir = export_dir
        super().__init__(*args, directory=str(HERE), **kwargs)

    def translate_path(self, path):
        if path.startswith(EXPORT_URL):
            relative = path[len(EXPORT_URL) :].split("?", 1)[0].split("#", 1)[0]
            return str(self.export_dir / Path(relative).name)  # flat folder: no ../
        return super().translate_path(path)

    def log_message(self, *args):
        pass


def decode_picture(text: str, width: int, height: int) -> np.ndarray:
    """(H, W, 4) float32 linear RGBA, row 0 on top, from the page's base64 read-back."""
    pixels = np.frombuffer(base64.b64decode(text), "<f4").reshape(height, width, 4)
    return np.ascontiguousarray(pixels[::-1])  # WebGL reads the bottom row first


def render(
    export_dir: Path,
    light_index: int,
    out: Path,
    *,
    map_size: int = DEFAULT_MAP_SIZE,
    bias: float = 0.0,
    normal_bias: float = 0.0,
    shadow_type: str = "PCFShadowMap",
    bounds: str = "export",
) -> dict:
    """Render light ``light_index`` of ``export_dir`` and write on.exr, off.exr, render.json
    to ``out``; returns render.json's content."""
    from playwright.sync_api import sync_playwright  # optional: pip install playwright

    camera = json.loads((export_dir / "camera.json").read_text())
    handler = functools.partial(ExportAndPageHandler, export_dir=export_dir.resolve())
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page()
                errors: list[str] = []
                page.on("pageerror", lambda error: errors.append(str(error)))
                page.goto(f"http://127.0.0.1:{server.server_port}/index.html")
                page.wait_for_function("window.renderReady === true")
                page.set_default_timeout(RENDER_TIMEOUT_MS)
                result = page.evaluate(
                    "options => window.renderShadowPair(options)",
                    {
                        "gltf": EXPORT_URL + camera["gltf"],
                        "camera": camera,
                        "light": light_index,
                        "mapSize": map_size,
                        "bias": bias,
                        "normalBias": normal_bias,
                        "shadowType": shadow_type,
                        "bounds": bounds,
                    },
                )
                if errors:
                    raise RuntimeError(f"three.js page error: {errors[0]}")
            finally:
                browser.close()
    finally:
        server.shutdown()
        server.server_close()

    width, height = result["width"], result["height"]
    out.mkdir(parents=True, exist_ok=True)
    for key in ("on", "off"):
        picture = decode_picture(result.pop(key), width, height)
        oiio.ImageBuf(picture).write(str(out / f"{key}.exr"), oiio.FLOAT)
    result["settings"] = {
        "light": light_index,
        "map_size": map_size,
        "bias": bias,
        "normal_bias": normal_bias,
        "shadow_type": shadow_type,
        "bounds": bounds,
    }
    (out / "render.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("export_dir", type=Path, help="folder written by `shadowproof export`")
    parser.add_argument("--light", type=int, default=0, metavar="K", help="light index")
    parser.add_argument("-o", "--out", type=Path, required=True, metavar="DIR")
    parser.add_argument("--map-size", type=int, default=DEFAULT_MAP_SIZE)
    parser.add_argument("--bias", type=float, default=0.0, help="light.shadow.bias")
    parser.add_argument("--normal-bias", type=float, default=0.0, help="light.shadow.normalBias")
    parser.add_argument(
        "--shadow-type",
        default="PCFShadowMap",
        choices=["BasicShadowMap", "PCFShadowMap", "PCFSoftShadowMap", "VSMShadowMap"],
    )
    parser.add_argument(
        "--bounds",
        choices=["export", "default"],
        default="export",
        help="directional shadow camera: camera.json's shadow_bounds, or three.js' defaults",
    )
    args = parser.parse_args(argv)
    result = render(
        args.export_dir,
        args.light,
        args.out,
        map_size=args.map_size,
        bias=args.bias,
        normal_bias=args.normal_bias,
        shadow_type=args.shadow_type,
        bounds=args.bounds,
    )
    print(f"three.js r{result['revision']} on {result['renderer']}")
    for which in ("defaults", "used"):
        seen = result[which]["caster_vertices_in_shadow_camera"]
        inside = ", ".join(
            f"{name} {count['inside']}/{count['total']}" for name, count in (seen or {}).items()
        )
        print(
            f"{which} shadow camera {result[which]['shadow_camera']}"
            + (f"; caster vertices inside: {inside}" if seen else "")
        )
    print(f"wrote {args.out / 'on.exr'}, {args.out / 'off.exr'}, {args.out / 'render.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
