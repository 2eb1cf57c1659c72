"""Resolve the README's install against the public package index alone, on several platforms.

    python scripts/check_lock_public.py                  # Linux x86_64, macOS arm64, Windows amd64
    python scripts/check_lock_public.py --platform linux # one of them

Run it (Python 3.11+) on purpose whenever requirements/lock.txt changes (it downloads package
metadata; the test suite never runs it). pip runs isolated: this machine's configuration, extra
indexes, local wheel folders and constraint files are ignored, so what resolves here resolves for a user
of the default index.

Linux resolves the README's command itself with pip (`pip install -c requirements/lock.txt -e
".[dev,ray,warp]"`). macOS and Windows resolve the same requirements, read from pyproject.toml, with
`uv pip compile --python-platform` (pip evaluates environment markers for the machine it runs on, so it
cannot resolve for another platform; uv can): a pin with no wheel there shows up. uv is a tool of this
script only, not a dependency of the project (`pip install uv`).
Prints one line per platform and exits non-zero if any fails.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements" / "lock.txt"
EXTRAS = ("dev", "ray", "warp")
# uv's target triples; macOS 14 is the oldest that torch 2.13 ships arm64 wheels for.
PLATFORMS = {
    "linux": None,  # this machine: the README's command as written, resolved by pip
    "macos": ("aarch64-apple-darwin", {"MACOSX_DEPLOYMENT_TARGET": "14.0"}),
    "windows": ("x86_64-pc-windows-msvc", {}),
}


def project_requirements() -> list[str]:
    """pyproject's dependencies and the README's extras, with the project's own extras expanded."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras, wanted, seen = project["optional-dependencies"], list(EXTRAS), set()
    requirements = list(project["dependencies"])
    while wanted:
        extra = wanted.pop()
        if extra in seen:
            continue
        seen.add(extra)
        for requirement in extras[extra]:
            own = re.fullmatch(r"fe-envs\[(.+)\]", requirement.replace(" ", ""))
            if own:
                wanted.extend(own.group(1).split(","))
            else:
                requirements.append(requirement)
    return requirements


def isolated_environment() -> dict[str, str]:
    """The environment without pip's settings (--isolated ignores PIP_* variables too; belt and braces)."""
    return {key: value for key, value in os.environ.items() if not key.startswith("PIP_")}


def resolve(platform: str, workdir: Path) -> tuple[bool, str]:
    """Dry-run the install for one platform; returns (ok, one-line summary)."""
    target = PLATFORMS[platform]
    env = isolated_environment()
    if target is None:
        report = workdir / "linux.json"
        command = [sys.executable, "-m", "pip", "--isolated", "--disable-pip-version-check", "install"]
        command += ["--dry-run", "--ignore-installed", "--quiet", "--report", str(report), "-c", str(LOCK)]
        command += ["-e", f"{ROOT}[{','.join(EXTRAS)}]"]
    else:
        triple, extra_env = target
        env.update(extra_env)
        requirements, resolved = workdir / "requirements.in", workdir / f"{platform}.txt"
        requirements.write_text("\n".join(project_requirements()) + "\n")
        command = [sys.executable, "-m", "uv", "pip", "compile", "--no-config", "--quiet"]
        command += ["--python-version", "3.11", "--python-platform", triple, "-c", str(LOCK)]
        command += [str(requirements), "-o", str(resolved)]
    done = subprocess.run(command, capture_output=True, text=True, env=env)
    if done.returncode != 0:
        errors = [
            line.strip() for line in done.stderr.splitlines() if line.strip() and "[notice]" not in line
        ]
        return False, f"{platform}: FAILED: " + " | ".join(errors[-3:])
    if target is None:
        installs = json.loads(report.read_text())["install"]
        versions = {item["metadata"]["name"].lower(): item["metadata"]["version"] for item in installs}
    else:
        pins = re.findall(r"^([A-Za-z0-9_.\-]+)==(\S+)", resolved.read_text(), flags=re.MULTILINE)
        versions = {name.lower(): version for name, version in pins}
    local = sorted(f"{name}=={v}" for name, v in versions.items() if "+" in v)
    if local:
        return False, f"{platform}: FAILED: local version labels resolved: {', '.join(local)}"
    return True, f"{platform}: ok, {len(versions)} packages (torch {versions.get('torch', 'absent')})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--platform", choices=sorted(PLATFORMS), action="append", help="default: all")
    args = parser.parse_args()
    ok = True
    with tempfile.TemporaryDirectory() as workdir:
        for platform in args.platform or list(PLATFORMS):
            passed, line = resolve(platform, Path(workdir))
            print(line, flush=True)
            ok &= passed
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
