"""Drive headless chromium over the DevTools protocol (aiohttp): open a URL, run JS steps, screenshot.

Usage: python docs/img/mlflow_cdp.py URL OUT_PNG [JS ...]   (chromium already listening on :9222)
Each JS step is evaluated in the page after the previous one, 4 s apart (React re-renders).
$CDP_WAIT: seconds to let the page load first (default 12; the Rerun web viewer's wasm takes ~45);
$CDP_SIZE: the window, WIDTHxHEIGHT (default 2200x1000).
"""

import asyncio
import base64
import json
import os
import sys

import aiohttp


async def main(url: str, out: str, steps: list[str]) -> None:
    async with aiohttp.ClientSession() as http:
        async with http.put(f"http://127.0.0.1:9222/json/new?{url}") as r:
            ws_url = json.loads(await r.text())["webSocketDebuggerUrl"]
        async with http.ws_connect(ws_url, max_msg_size=0) as ws:
            n = 0

            async def call(method: str, **params):
                nonlocal n
                n += 1
                await ws.send_json({"id": n, "method": method, "params": params})
                while True:
                    msg = await ws.receive_json()
                    if msg.get("id") == n:
                        return msg.get("result", {})

            width, height = map(int, os.environ.get("CDP_SIZE", "2200x1000").split("x"))
            await call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
            await call("Page.enable")
            await call("Page.navigate", url=url)
            await asyncio.sleep(float(os.environ.get("CDP_WAIT", "12")))
            for js in steps:
                res = await call("Runtime.evaluate", expression=js, returnByValue=True)
                print("step:", json.dumps(res.get("result", {}).get("value"))[:300], flush=True)
                await asyncio.sleep(4)
            shot = await call("Page.captureScreenshot", format="png")
            with open(out, "wb") as f:
                f.write(base64.b64decode(shot["data"]))


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], sys.argv[2], sys.argv[3:]))
