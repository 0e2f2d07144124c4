"""Make ``dvc plots show`` work without a network: an HTML page template with Vega inline.

DVC's own page loads Vega, Vega-Lite and Vega-Embed from a CDN (``dvc_render``'s
``VegaRenderer.SCRIPTS``), so offline the page it writes is blank. This fetches the same pinned
versions with npm (the npm registry's own client, which checks each tarball's integrity hash),
writes ``.dvc/plots/offline.html`` with the three minified scripts inline (not committed: the
libraries are not ours; their licence headers stay in the minified files) and points DVC at it in
``.dvc/config.local`` (``plots.html_template``). ``make install`` runs it; without npm it says so,
writes nothing, and ``dvc plots show`` keeps DVC's CDN page.

    python tools/plots_offline.py            # from the repository's folder
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / ".dvc" / "plots" / "offline.html"
#: The file of each package that DVC's CDN URL names.
#: npm without a registry can wait for minutes; ``make install`` must not.
NPM_TIMEOUT_S = 120
BUILDS = {"vega": "build/vega.min.js", "vega-lite": "build/vega-lite.min.js", "vega-embed": "build/vega-embed.min.js"}
PAGE = """<!DOCTYPE html>
<html>
<head>
    {{refresh_tag}}
    <title>DVC Plot</title>
    <meta charset="utf-8">
{scripts}
    <style>
        table {{
            border-spacing: 15px;
        }}
    </style>
</head>
<body>
    {{plot_divs}}
</body>
</html>
"""


def pinned_versions() -> dict[str, str]:
    """``{package: version}`` of the scripts the installed dvc_render loads from its CDN."""
    from dvc_render.vega import VegaRenderer

    found = dict(re.findall(r"npm/([a-z-]+)@([\d.]+)", VegaRenderer.SCRIPTS))
    missing = set(BUILDS) - set(found)
    if missing:
        raise SystemExit(f"plots_offline: dvc_render's SCRIPTS no longer name {sorted(missing)}: {VegaRenderer.SCRIPTS!r}")
    return {name: found[name] for name in BUILDS}


def fetch(versions: dict[str, str], folder: Path) -> dict[str, str]:
    """``npm pack`` each package into ``folder``; returns ``{package: minified script}``."""
    specs = [f"{name}@{v}" for name, v in versions.items()]
    subprocess.run(["npm", "pack", "--silent", *specs], cwd=folder, check=True, capture_output=True, text=True,
                   timeout=NPM_TIMEOUT_S)
    out = {}
    for name, version in versions.items():
        with tarfile.open(folder / f"{name}-{version}.tgz") as tar:
            member = tar.extractfile(f"package/{BUILDS[name]}")
            if member is None:
                raise SystemExit(f"plots_offline: {name}@{version} has no {BUILDS[name]}")
            out[name] = member.read().decode("utf-8")
    return out


def page(scripts: dict[str, str]) -> str:
    """The page template DVC fills (``{plot_divs}``, ``{refresh_tag}``), scripts inline, in order."""
    blocks = []
    for name, js in scripts.items():
        if "</script" in js.lower():
            js = re.sub(r"</(script)", r"<\\/\1", js, flags=re.IGNORECASE)
        blocks.append(f"    <!-- {name} (npm), inline so that the page needs no network -->\n    <script>{js}</script>")
    return PAGE.format(scripts="\n".join(blocks))


def main() -> int:
    if shutil.which("npm") is None:
        print("plots_offline: npm not found; `dvc plots show` will load Vega from its CDN (needs a network)", file=sys.stderr)
        return 0
    versions = pinned_versions()
    with tempfile.TemporaryDirectory(prefix="plots-offline-") as tmp:
        try:
            scripts = fetch(versions, Path(tmp))
        except subprocess.CalledProcessError as e:
            print(f"plots_offline: npm pack failed ({e.stderr.strip()[:300]}); `dvc plots show` keeps DVC's CDN page",
                  file=sys.stderr)
            return 0
        except (subprocess.TimeoutExpired, OSError) as e:
            print(f"plots_offline: npm pack did not finish ({e}); `dvc plots show` keeps DVC's CDN page", file=sys.stderr)
            return 0
    OUT.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = OUT.with_suffix(".html.tmp")
    tmp_out.write_text(page(scripts), encoding="utf-8")
    tmp_out.replace(OUT)
    subprocess.run([sys.executable, "-m", "dvc", "config", "--local", "plots.html_template", "plots/offline.html"],
                   cwd=ROOT, check=True)
    print(f"plots_offline: {OUT.relative_to(ROOT)} ({OUT.stat().st_size // 1024} KiB: "
          + ", ".join(f"{k}@{v}" for k, v in versions.items()) + "); dvc plots show now works offline")
    return 0


if __name__ == "__main__":
    sys.exit(main())
