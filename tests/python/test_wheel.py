"""The portable wheel on a bare machine (README, "With pip"; tools/wheel.sh).

tools/wheel.sh's wheel is installed with pip by a normal user of a Debian 12 root
filesystem made by ``debootstrap --variant=minbase`` with only python3, python3-venv and
ca-certificates added: no compiler, no HDF5, no Eigen. As that user it runs the README's
main command, ``grainca run`` killed with SIGKILL once a checkpoint is in place and
``grainca resume``, ``grainca info`` and ``python -m grainca plot``, and every file it
writes is the source build's (this environment's grainca), byte for byte.

Needs root (debootstrap, chroot, a mount namespace for /proc and /dev), debootstrap and
unshare, and the network: the Debian mirror apt uses (read from /etc/apt/sources.list*)
and PyPI. Elsewhere it skips with the reason, except under CI, where it fails. The root
filesystem is made once and kept in $GRAINCA_BUILD_DIR/bare-bookworm (tools/test.sh's
build folder, build/ by default; about 280 MB, five minutes to make here), with the
user's pip cache; each run starts a new virtual environment and work folder in it.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

import grainca
from _grainca_cli import ENV, exe

REPO = Path(__file__).resolve().parents[2]
BUILD = Path(os.environ.get("GRAINCA_BUILD_DIR") or REPO / "build")
SUITE = "bookworm"
PACKAGES = ("python3", "python3-venv", "ca-certificates")
USER, UID = "tester", 1000
# The library path of every glibc system the wheel's tag admits: where a bare machine
# would find a library the wheel failed to bundle.
SYSTEM_LIBS = ("/lib/", "/lib64/", "/usr/lib/")


def _needs(ok: bool, reason: str) -> None:
    if ok:
        return
    if os.environ.get("CI"):
        pytest.fail(f"the bare-machine test of the wheel cannot run: {reason}")
    pytest.skip(reason)


def apt_mirror() -> str:
    """The Debian mirror apt uses here (/etc/apt/sources.list and sources.list.d: one-line
    and deb822 entries), preferring one that lists this suite."""
    entries = []  # (uris, suites) of each "deb" entry
    apt = Path("/etc/apt")
    for f in [apt / "sources.list", *sorted((apt / "sources.list.d").glob("*"))]:
        try:
            text = f.read_text()
        except OSError:
            continue
        if f.suffix == ".sources":
            for block in re.split(r"\n\s*\n", text):
                fields = dict(re.findall(r"^([A-Za-z-]+):\s*(.*)$", block, re.M))
                if "deb" in fields.get("Types", "").split():
                    entries.append((fields.get("URIs", "").split(), fields.get("Suites", "").split()))
        elif f.name == "sources.list" or f.suffix == ".list":
            for line in text.splitlines():
                words = re.sub(r"\[[^]]*\]", "", line.split("#")[0]).split()
                if len(words) >= 3 and words[0] == "deb":
                    entries.append(([words[1]], [words[2]]))
    for want in (lambda s: SUITE in s, lambda s: any(x.split("-")[0] == x for x in s)):
        for uris, suites in entries:
            if want(suites) and uris and "security" not in uris[0]:
                return uris[0]
    return "http://deb.debian.org/debian"


def in_namespace(argv: list[str], timeout: float, **kw) -> subprocess.CompletedProcess:
    """argv in a mount and PID namespace of its own: whatever it mounts is gone when it
    ends, and so is every process it started, on every path."""
    return subprocess.run(["unshare", "--mount", "--propagation", "private", "--pid", "--fork", "--kill-child",
                           *argv], capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL, **kw)


# Runs "$@" chrooted into $1 with /proc and /dev mounted, and unmounts them after.
CHROOT = r"""
set -eu
root=$1; shift
mount -t proc proc "$root/proc"
mount --rbind /dev "$root/dev"
trap 'umount -R "$root/dev"; umount "$root/proc"' EXIT
chroot "$@"
"""


def chroot(root: Path, script: str, user: bool, timeout: float = 3600) -> subprocess.CompletedProcess:
    """A bash script in the root filesystem, as the normal user or as root, with a clean
    environment. pip is told to trust the system's certificates (ca-certificates, and
    the local ones copied in by ``rootfs``) rather than its own bundle."""
    path = "/usr/local/bin:/usr/bin:/bin" if user else "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
    env = ["/usr/bin/env", "-i", f"PATH={path}", "LANG=C.UTF-8", "OMP_WAIT_POLICY=PASSIVE",
           "PIP_CERT=/etc/ssl/certs/ca-certificates.crt", "PIP_DISABLE_PIP_VERSION_CHECK=1", "PIP_NO_INPUT=1",
           "PIP_DEFAULT_TIMEOUT=180"]
    if user:
        env += [f"HOME=/home/{USER}", f"USER={USER}", f"LOGNAME={USER}"]
    spec = [f"--userspec={UID}:{UID}"] if user else []
    return in_namespace(["sh", "-c", CHROOT, "chroot", str(root), *spec, str(root), *env, "/bin/bash", "-c", script],
                        timeout)


@pytest.fixture(scope="module")
def rootfs() -> Path:
    """The bare Debian 12, made once by debootstrap and kept under the build folder."""
    _needs(sys.platform == "linux" and os.uname().machine == "x86_64", "needs x86-64 Linux")
    _needs(os.geteuid() == 0, "needs root (debootstrap, chroot and mounts); tools/setup.sh as root installs debootstrap")
    for tool in ("debootstrap", "unshare", "chroot"):
        _needs(shutil.which(tool) is not None, f"needs {tool} (tools/setup.sh as root installs it)")
    root = BUILD / f"bare-{SUITE}"
    stamp = root / ".grainca-rootfs"
    made_by = f"debootstrap --variant=minbase --include={','.join(PACKAGES)} {SUITE}"
    if not (stamp.is_file() and stamp.read_text() == made_by):
        partial = BUILD / f"bare-{SUITE}.partial"
        for d in (partial, root):
            shutil.rmtree(d, ignore_errors=True)
        BUILD.mkdir(parents=True, exist_ok=True)
        r = in_namespace(["debootstrap", "--variant=minbase", f"--include={','.join(PACKAGES)}", SUITE, str(partial),
                          apt_mirror()], timeout=3600)
        assert r.returncode == 0, f"debootstrap failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
        (partial / stamp.name).write_text(made_by)
        partial.rename(root)  # only a complete root filesystem is ever used
    # The network as this machine has it: its resolver, and the certificates it trusts
    # beyond Debian's (a local CA that signs what the egress proxy shows, say).
    shutil.copyfile("/etc/resolv.conf", root / "etc" / "resolv.conf")
    local_cas = sorted(Path("/usr/local/share/ca-certificates").glob("*.crt"))
    if local_cas:
        for ca in local_cas:
            shutil.copyfile(ca, root / "usr" / "local" / "share" / "ca-certificates" / ca.name)
        r = chroot(root, "update-ca-certificates >/dev/null", user=False, timeout=600)
        assert r.returncode == 0, r.stderr
    # The normal user: an entry in passwd and group, and a home that keeps pip's cache.
    for name, line in (("passwd", f"{USER}:x:{UID}:{UID}::/home/{USER}:/bin/bash\n"), ("group", f"{USER}:x:{UID}:\n")):
        f = root / "etc" / name
        if f"\n{USER}:" not in "\n" + f.read_text():
            with f.open("a") as out:
                out.write(line)
    home = root / "home" / USER
    home.mkdir(parents=True, exist_ok=True)
    os.chown(home, UID, UID)
    return root


@pytest.fixture(scope="module")
def wheel(rootfs, tmp_path_factory) -> Path:
    """tools/wheel.sh's wheel, for the root filesystem's Python."""
    py = os.path.basename(os.path.realpath(rootfs / "usr" / "bin" / "python3"))  # python3.11
    _needs(py == f"python{sys.version_info[0]}.{sys.version_info[1]}",
           f"the bare Debian has {py} and a wheel is built for the Python that builds it ({sys.version.split()[0]})")
    d = tmp_path_factory.mktemp("wheel")
    r = subprocess.run(["bash", str(REPO / "tools" / "wheel.sh"), str(d)], capture_output=True, text=True,
                       timeout=3600, stdin=subprocess.DEVNULL, env=dict(os.environ, PYTHON=sys.executable))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    (w,) = d.glob("grainca-*.whl")
    tag = f"cp{sys.version_info[0]}{sys.version_info[1]}"
    assert re.fullmatch(rf"grainca-{re.escape(grainca.__version__)}-{tag}-{tag}-manylinux_2_\d+_x86_64\.whl", w.name), w.name
    return w


def pins() -> list[str]:
    """name==version of every distribution grainca needs here, found through the
    requirements of what is installed: the bare machine gets the same releases from
    PyPI, so that its figures (matplotlib, Pillow, their fonts and zlib) can be compared
    byte for byte too."""
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    found, todo = {}, ["grainca"]
    while todo:
        for spec in metadata.distribution(todo.pop()).requires or []:
            req = Requirement(spec)
            if req.marker and not req.marker.evaluate({"extra": ""}):
                continue
            name = canonicalize_name(req.name)
            if name not in found:
                found[name] = metadata.version(req.name)
                todo.append(req.name)
    return [f"{n}=={v}" for n, v in sorted(found.items())]


# grainca run, killed with SIGKILL in the middle: after its first checkpoint and while
# it holds at a later step (GRAINCA_HOLD_AT_STEP, docs/output.md), so on a machine of any
# speed the kill lands before the end. It waits on the run's own JSON event records,
# never on time.
KILL = r"""
import json, os, signal, subprocess, sys
scene, out, hold = sys.argv[1:4]
env = dict(os.environ, GRAINCA_HOLD_AT_STEP=hold)
with subprocess.Popen(["grainca", "run", scene, "-o", out, "--progress-format", "json"], stdin=subprocess.DEVNULL,
                      stderr=subprocess.PIPE, text=True, env=env) as p:
    checkpoints, held = [], None
    for line in p.stderr:
        rec = json.loads(line)
        if rec.get("event") == "checkpoint":
            checkpoints.append(rec["step"])
        if rec.get("event") == "hold":
            held = rec["step"]
            p.send_signal(signal.SIGKILL)
            break
    p.communicate()
print(json.dumps({"killed": p.returncode == -signal.SIGKILL, "held_at": held, "checkpoints": checkpoints,
                  "finished": os.path.exists(out)}))
"""

# As the normal user on the bare machine, from an empty virtual environment.
BARE = r"""
set -euo pipefail
cd "$HOME"
# Bare: no compiler, no CMake, no HDF5, no Eigen.
for tool in cc gcc c++ cmake; do
  if command -v "$tool"; then echo "not a bare machine: $tool is installed" >&2; exit 1; fi
done
if compgen -G "/usr/lib/x86_64-linux-gnu/libhdf5*" || [ -e /usr/include/eigen3 ]; then
  echo "not a bare machine: HDF5 or Eigen is installed" >&2; exit 1
fi
rm -rf venv work && mkdir work && cp -r in/scenes work/
python3 -m venv venv
. venv/bin/activate
pip install --quiet -c in/constraints.txt in/*.whl
cd work
# Every library of the installed executable found, and where (the test reads this).
ldd "$(python -c 'import grainca.executable as e; print(e.find_executable())')" > ldd.txt
command -v grainca > which.txt
python3 -m grainca scenes/default.toml -o out
python3 ../in/kill.py scenes/run.toml run.h5 750 > kill.json
grainca resume run.h5
grainca info run.h5 > info.txt
python -m grainca plot run.h5 -o plots
"""


def _files(d: Path) -> dict:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_the_wheel_runs_on_a_bare_debian_and_writes_the_source_builds_files(rootfs, wheel, tmp_path):
    # grainca run's scene: the default scene with a checkpoint every 0.25 of its 5 model
    # time units (every 500 of 10^4 steps), killed while it holds at step 750.
    default = REPO / "scenes" / "default.toml"
    sc = grainca.load_scene(default)
    sc["output"]["checkpoint_every"] = 0.25
    scenes = {"default.toml": default.read_text(), "run.toml": grainca._core.scene_text(sc)}

    home = rootfs / "home" / USER
    shutil.rmtree(home / "in", ignore_errors=True)
    (home / "in" / "scenes").mkdir(parents=True)
    for name, text in scenes.items():
        (home / "in" / "scenes" / name).write_text(text)
    shutil.copy(wheel, home / "in")
    (home / "in" / "kill.py").write_text(KILL)
    (home / "in" / "constraints.txt").write_text("\n".join(pins()) + "\n")
    for p in [home / "in", *(home / "in").rglob("*")]:
        os.chown(p, UID, UID)

    r = chroot(rootfs, BARE, user=True)
    assert r.returncode == 0, f"on the bare machine:\n{r.stdout[-4000:]}\n{r.stderr[-4000:]}"
    bare = home / "work"

    # The PATH's grainca is the one pip installed, and the executable it runs finds
    # every library it loads (no "not found"), HDF5's in the wheel, not on the system.
    assert (bare / "which.txt").read_text().strip() == f"/home/{USER}/venv/bin/grainca"
    ldd = (bare / "ldd.txt").read_text()
    assert "not found" not in ldd, ldd
    found = dict(re.findall(r"^\s*(\S+) => (\S+)", ldd, re.M))
    bundled = f"/home/{USER}/venv/lib/{os.path.basename(os.path.realpath(rootfs / 'usr/bin/python3'))}" \
              "/site-packages/grainca.libs/"
    where = {lib: os.path.normpath(path) for lib, path in found.items()}
    assert sorted(lib.split("-")[0] for lib in where if lib.startswith("libhdf5")) == ["libhdf5_serial",
                                                                                      "libhdf5_serial_hl"], ldd
    for lib, path in where.items():
        assert path.startswith(bundled) if lib.startswith("libhdf5") else path.startswith((bundled, *SYSTEM_LIBS)), \
            (lib, path)
    # The kill came after a checkpoint and before the end: resume took it up at step 500.
    kill = json.loads((bare / "kill.json").read_text())
    assert kill == {"killed": True, "held_at": 750, "checkpoints": [500], "finished": False}, kill

    # The same commands with the source build, here.
    ref = tmp_path / "ref"
    (ref / "scenes").mkdir(parents=True)
    for name, text in scenes.items():
        (ref / "scenes" / name).write_text(text)

    def here(*argv):
        p = subprocess.run([str(a) for a in argv], cwd=ref, capture_output=True, text=True, timeout=1800,
                           stdin=subprocess.DEVNULL, env=ENV)
        assert p.returncode == 0, p.stderr
        return p.stdout

    here(sys.executable, "-m", "grainca", "scenes/default.toml", "-o", "out")
    here(exe(), "run", "scenes/run.toml", "-o", "run.h5")
    (ref / "info.txt").write_text(here(exe(), "info", "run.h5"))
    here(sys.executable, "-m", "grainca", "plot", "run.h5", "-o", "plots")

    ours, theirs = _files(ref), _files(bare)
    for name in ("ldd.txt", "which.txt", "kill.json"):
        del theirs[name]
    assert sorted(theirs) == sorted(ours)
    assert {"out/default.h5", "out/default.png", "run.h5", "info.txt"} <= ours.keys()
    assert any(n.startswith("plots/") and n.endswith(".png") for n in ours)
    differ = [n for n in ours if ours[n] != theirs[n]]
    assert not differ, f"the wheel on the bare machine wrote other bytes than the source build: {differ}"
