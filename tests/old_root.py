"""An older Linux with no Python, as a test helper: a Debian root to run the C hosts and FMUs in.

- ``old_root(suite)``: a Debian root of ``suite`` (``bullseye``: Debian 11, glibc 2.31; ``bookworm``:
  Debian 12, glibc 2.36) that holds the C runtime a C host and the FMUs' binaries link (libc6,
  libgcc-s1, libstdc++6 and what they depend on) and no Python.  Made once per user in the cache
  (``<cache>/roots/<suite>-<way>``), under a lock, in a private folder renamed into place when complete.
  Two ways (``$FTQ_ROOT_WAY``): ``archive``, the default, with the standard library alone: the
  signed ``InRelease`` (checked with gpgv and Debian's keyring where they exist), its
  ``Packages.xz`` (checked against the SHA256 it states) and each ``.deb`` (checked against the
  index), unpacked in Python (ar, then tar), about 4 s; or ``debootstrap --variant=minbase``, a
  whole minimal Debian (a shell, coreutils, dpkg), about 2 min, where debootstrap is installed.
- ``in_root(root, cmd, binds)``: ``cmd`` chrooted into a private view of the root, in a mount
  namespace (``unshare -m``; ``unshare -rm`` maps the user to root where we are not): a tmpfs with
  the root's folders bound read-only, /proc, a /dev of ``DEVICES`` alone, and each path of
  ``binds`` (the hosts, the FMU folders) bound at the same absolute path, so that the hosts'
  arguments need no translation.
- ``old_c_host(out, fmi)``: tests/hosts/fmi2_host.c or fmi3_host.c compiled with zig for glibc 2.17
  (PyPI's ``ziglang``), so that one binary runs both here and in the older root.
- ``check_*``: the checks of an FMU folder in a root against the same FMU in the same host here,
  bit for bit (the 17-digit rows of the hosts, which round-trip every double).
"""

from __future__ import annotations

import hashlib
import io
import lzma
import os
import re
import shlex
import shutil
import subprocess
import sys
import tarfile
import tempfile
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from c_host import BARE_ENV, HERE, host_args

MIRROR = "http://deb.debian.org/debian"
KEYRING = Path("/usr/share/keyrings/debian-archive-keyring.gpg")
#: the Debian release and glibc of each suite the tests make a root of
SUITES = {"bullseye": ("11", "2.31"), "bookworm": ("12", "2.36")}
#: what a C host and the FMUs' binaries link (libc, libm, libdl, libgcc_s, libstdc++): with their
#: Depends and Pre-Depends, the whole root of the archive way
RUNTIME = ("libc6", "libgcc-s1", "libstdc++6")
#: the folders of a root that the bound paths of ``in_root`` may not go through
SYSTEM = {"bin", "boot", "dev", "etc", "lib", "lib32", "lib64", "libx32", "proc", "sbin", "sys", "usr", "var"}
#: the devices a view of a root has (its /dev is a tmpfs with these bound)
DEVICES = ("null", "zero", "random", "urandom")
VIEW = ".view"  # an empty folder of every root: the mount point of its private views
STAMP = ".ftq-root"  # the file a root's maker writes last: how it was made and from which packages


# -- the archive: signed release, index, packages ---------------------------------------------------------


def fetch(url: str) -> bytes:
    """The bytes at ``url`` (the Debian mirror), or a skip where the network cannot reach it."""
    try:
        with urllib.request.urlopen(url, timeout=60) as response:
            return response.read()
    except (urllib.error.URLError, OSError) as exc:
        pytest.skip(f"an older root needs Debian's archive, and {url} cannot be fetched: {exc}")


def release(suite: str) -> str:
    """The suite's ``InRelease``, its signature checked with gpgv against Debian's keyring where both
    exist (on Debian they do); elsewhere its text as fetched (the hashes in it still hold below)."""
    if not (shutil.which("gpgv") and KEYRING.is_file()):  # nothing unchecked is unpacked and run as root
        pytest.skip(f"an older root is made only from a signed archive: no gpgv or no {KEYRING} here")
    signed = fetch(f"{MIRROR}/dists/{suite}/InRelease")
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "InRelease").write_bytes(signed)
        cmd = ["gpgv", "--keyring", str(KEYRING), "--output", "-", str(Path(tmp) / "InRelease")]
        proc = subprocess.run(cmd, capture_output=True, timeout=120)
    assert proc.returncode == 0, f"{suite}'s InRelease: bad signature: {proc.stderr.decode()}"
    return proc.stdout.decode()


def release_sha256(text: str, name: str) -> str:
    """The SHA256 the release ``text`` states for the file ``name`` (``main/binary-amd64/Packages.xz``)."""
    section = text.split("SHA256:", 1)[1]
    for line in section.splitlines()[1:]:
        if not line.startswith(" "):
            break
        digest, _size, path = line.split()
        if path == name:
            return digest
    raise AssertionError(f"the release states no SHA256 for {name}")


def checked(data: bytes, sha256: str, label: str) -> bytes:
    """``data``, asserted to have the SHA256 ``sha256``."""
    assert hashlib.sha256(data).hexdigest() == sha256, f"{label}: SHA256 differs from the signed index"
    return data


FIELDS = ("Package", "Version", "Filename", "SHA256", "Depends", "Pre-Depends")


def packages_index(suite: str) -> dict[str, dict[str, str]]:
    """The suite's amd64 package index (main), checked against the release: {package: its fields}."""
    name = "main/binary-amd64/Packages.xz"
    packed = checked(fetch(f"{MIRROR}/dists/{suite}/{name}"), release_sha256(release(suite), name), name)
    index = {}
    for stanza in lzma.decompress(packed).decode().split("\n\n"):
        fields = dict(line.split(": ", 1) for line in stanza.splitlines() if line.startswith(FIELDS))
        if "Package" in fields:
            index[fields["Package"]] = fields
    return index


def closure(index: dict[str, dict[str, str]], wanted=RUNTIME) -> list[str]:
    """``wanted`` and all that they Depend or Pre-Depend on (an alternative: the first one in the
    index), sorted."""
    seen, todo = set(), list(wanted)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        fields = index[name]
        for relation in ", ".join(filter(None, (fields.get("Depends"), fields.get("Pre-Depends")))).split(","):
            choices = [re.split(r"[\s(:]", alt.strip(), maxsplit=1)[0] for alt in relation.split("|")]
            todo += [next(c for c in choices if c in index)] if relation.strip() else []
    return sorted(seen)


def _runtime_files(member: tarfile.TarInfo, dest: str) -> tarfile.TarInfo | None:
    """tarfile's ``tar`` filter (no member outside ``dest``, no absolute or ``..`` names), and no
    device, FIFO or hard link (a C runtime needs files, folders and symbolic links only)."""
    if not (member.isfile() or member.isdir() or member.issym()):
        return None
    return tarfile.tar_filter(member, dest)


def unpack_deb(data: bytes, dest: Path) -> None:
    """Unpack the files of a .deb (an ar archive: debian-binary, control.tar.*, data.tar.*) into ``dest``."""
    assert data[:8] == b"!<arch>\n", "not a .deb (ar archive)"
    at = 8
    while at < len(data):
        header = data[at : at + 60]
        name, size = header[:16].decode().strip().rstrip("/"), int(header[48:58])
        body = data[at + 60 : at + 60 + size]
        at += 60 + size + size % 2
        if name.startswith("data.tar"):
            with tarfile.open(fileobj=io.BytesIO(body)) as tar:
                tar.extractall(dest, filter=_runtime_files)
            return
    raise AssertionError("a .deb without data.tar")


def make_root_from_archive(suite: str, dest: Path) -> str:
    """``dest`` made a root of ``suite``'s RUNTIME packages, each checked against the signed index;
    returns what it holds (one ``package version`` a line)."""
    if not hasattr(tarfile, "tar_filter"):  # Python 3.10.12, 3.11.4 and newer
        pytest.skip("an older root is unpacked with tarfile's filters, which this Python lacks")
    index = packages_index(suite)
    names = closure(index)
    assert not [n for n in names if "python" in n], names
    for name in names:
        fields = index[name]
        deb = checked(fetch(f"{MIRROR}/{fields['Filename']}"), fields["SHA256"], fields["Filename"])
        unpack_deb(deb, dest)
    return "".join(f"{n} {index[n]['Version']}\n" for n in names)


def make_root_with_debootstrap(suite: str, dest: Path) -> str:
    """``dest`` made a minimal Debian of ``suite`` by debootstrap (minbase); returns its packages."""
    cmd = ["debootstrap", "--variant=minbase", suite, str(dest), MIRROR]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    listed = subprocess.run(
        ["dpkg-query", f"--admindir={dest}/var/lib/dpkg", "-W", "-f", "${Package} ${Version}\\n"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    return listed.stdout


# -- the cached root --------------------------------------------------------------------------------------


def roots_dir() -> Path:
    """Where the roots are kept: ``<user cache>/roots`` (``paths.cache_root``)."""
    from ftq_fmu.paths import cache_root

    return cache_root() / "roots"


WAYS = ("archive", "debootstrap")


def root_way() -> str:
    """How the roots are made: ``$FTQ_ROOT_WAY``, ``archive`` (the default: the standard library and
    the archive alone, seconds) or ``debootstrap`` (a minbase Debian, minutes; needs debootstrap and root)."""
    way = os.environ.get("FTQ_ROOT_WAY") or "archive"
    assert way in WAYS, f"FTQ_ROOT_WAY={way!r}: one of {WAYS}"
    if way == "debootstrap" and not (shutil.which("debootstrap") or tool("debootstrap")):
        pytest.skip("FTQ_ROOT_WAY=debootstrap and debootstrap is not installed")
    if way == "debootstrap" and os.geteuid() != 0:
        pytest.skip("FTQ_ROOT_WAY=debootstrap needs root")
    return way


def make_root(suite: str, dest: Path, way: str = "archive") -> None:
    """``dest`` (a new folder) made a root of ``suite`` the given way, with its view folder and stamp."""
    maker = {"debootstrap": make_root_with_debootstrap, "archive": make_root_from_archive}[way]
    packages = maker(suite, dest)
    (dest / VIEW).mkdir(exist_ok=True)
    (dest / STAMP).write_text(f"suite {suite}\nway {way}\n{packages}")


def remove_unmounted(folder: Path) -> None:
    """Remove ``folder``, a root being made, unless something is mounted below it (a failed debootstrap
    may leave /proc or /dev there: left alone, never walked into)."""
    with open("/proc/self/mounts") as f:  # the kernel writes a space as \\040 (octal escapes)
        points = [re.sub(r"\\([0-7]{3})", lambda m: chr(int(m[1], 8)), line.split()[1]) for line in f]
    real = str(folder.resolve())
    if not any(p == real or p.startswith(f"{real}/") for p in points):
        shutil.rmtree(folder, ignore_errors=True)


def old_root(suite: str = "bullseye") -> Path:
    """The user's cached root of ``suite`` (``<roots>/<suite>-<way>``), made if missing (see the module
    docstring); skips where this machine cannot run a command in it."""
    reason = why_no_root()
    if reason:
        pytest.skip(reason)
    from sspmaster.cache import build_lock

    way = root_way()
    base = roots_dir()
    root = base / f"{suite}-{way}"
    with build_lock(base, f".{root.name}.lock"):
        if not (root / STAMP).is_file():
            tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}-", dir=base))
            print(f"making a Debian {suite} root ({way}) in {root}", file=sys.stderr)
            try:
                make_root(suite, tmp, way)
                remove_unmounted(root)
                os.rename(tmp, root)
            finally:
                remove_unmounted(tmp)
    return root


def stamp_version(root: Path, package: str) -> str | None:
    """The version of ``package`` that the root was made from (its stamp), or None."""
    for line in (root / STAMP).read_text().splitlines():
        if line.split(" ", 1)[0] == package:
            return line.split(" ", 1)[1]
    return None


# -- running in the root ----------------------------------------------------------------------------------


def tool(name: str) -> str | None:
    """The path of the program ``name`` on the PATH or in the system's sbin folders, or None."""
    return shutil.which(name) or shutil.which(name, path="/usr/sbin:/sbin:/usr/bin:/bin")


def namespace() -> list[str]:
    """The unshare command of a private mount namespace: ``-m`` as root, else ``-rm`` (the user mapped to root)."""
    private = [tool("unshare"), "-m", "--propagation", "private"]  # nothing mounted here reaches the machine
    return private if os.geteuid() == 0 else [*private, "-r"]


def why_no_root() -> str | None:
    """Why this machine cannot run a command in a root (no unshare or chroot, or no namespace), or None."""
    missing = [name for name in ("unshare", "chroot", "mount") if tool(name) is None]
    if missing:
        return f"running in an older root needs {' and '.join(missing)}"
    if sys.platform != "linux" or os.uname().machine != "x86_64":
        return "the older roots are Debian amd64: this is not x86_64 Linux"
    probe = subprocess.run([*namespace(), "true"], capture_output=True, text=True, timeout=60)
    if probe.returncode != 0:
        return f"a private mount namespace ({' '.join(namespace())}) cannot be made: {probe.stderr.strip()}"
    return None


def view_script(root: Path, binds: list[Path]) -> str:
    """The shell lines that make the private view of ``root`` with ``binds`` and chroot into it."""
    q = lambda path: shlex.quote(str(path))
    view = root / VIEW
    tops = {Path(p).resolve().parts[1] for p in binds}
    clash = tops & SYSTEM
    assert not clash, f"bound paths may not go through the root's system folders {sorted(clash)}"
    lines = ["set -e", f"mount -t tmpfs tmpfs {q(view)}"]
    for entry in sorted(os.scandir(root), key=lambda e: e.name):
        target = view / entry.name
        if entry.name in (VIEW, "proc", "dev") or entry.name in tops:
            continue
        if entry.is_symlink():
            lines.append(f"ln -s {q(os.readlink(entry.path))} {q(target)}")
        elif entry.is_dir():
            lines += [f"mkdir {q(target)}", f"mount --bind {q(entry.path)} {q(target)}"]
            lines.append(f"mount -o remount,bind,ro {q(target)}")
    lines += [f"mkdir {q(view / 'proc')}", f"mount --rbind /proc {q(view / 'proc')}"]
    lines += [f"mkdir {q(view / 'dev')}", f"mount -t tmpfs tmpfs {q(view / 'dev')}"]
    for device in DEVICES:  # no other device of the machine: no disk, no terminal
        lines += [f"touch {q(view / 'dev' / device)}", f"mount --bind /dev/{device} {q(view / 'dev' / device)}"]
    for path in (Path(p).resolve() for p in binds):
        inside = view / str(path).lstrip("/")
        make = f"mkdir -p {q(inside)}" if path.is_dir() else f"mkdir -p {q(inside.parent)} && touch {q(inside)}"
        lines += [make, f"mount --bind {q(path)} {q(inside)}"]
    lines.append(f'exec {q(tool("chroot"))} {q(view)} "$@"')
    return "\n".join(lines)


def in_root(root: Path, cmd: list[str], binds: list[Path], env: dict | None = None, timeout: float = 300):
    """Run ``cmd`` in a private view of ``root`` (see the module docstring), each of ``binds`` at its
    own path; returns the CompletedProcess (text)."""
    full = [*namespace(), "bash", "-c", view_script(root, binds), "bash", *map(str, cmd)]
    return subprocess.run(full, capture_output=True, text=True, env=env or BARE_ENV, timeout=timeout)


def root_glibc(root: Path) -> str:
    """The glibc version of the root, as its libc.so.6 prints it when run inside the root."""
    proc = in_root(root, ["/lib/x86_64-linux-gnu/libc.so.6"], [])
    found = re.search(r"release version (\d+\.\d+)", proc.stdout)
    assert proc.returncode == 0 and found, proc.stdout + proc.stderr
    return found.group(1)


def pythons_in(root: Path) -> list[str]:
    """Every python executable and libpython of the root (the paths inside it)."""
    found = []
    for folder, _dirs, files in os.walk(root):
        found += [os.path.join(folder, f) for f in files if re.match(r"(python[0-9.]*$|libpython)", f)]
    return sorted("/" + os.path.relpath(f, root) for f in found)


# -- the hosts --------------------------------------------------------------------------------------------


def zig_cc() -> list[str]:
    """zig's C compiler (``fmu.portable.zig``: PyPI's ziglang), or a skip where it is not installed."""
    from ftq_fmu.fmu.portable import zig

    exe = zig()
    if exe is None:
        pytest.skip("the hosts for an older root are compiled with zig: pip install ziglang (the [test] extra)")
    return [str(exe), "cc"]


def old_c_host(out: Path, fmi: int = 2, glibc: str = "2.17") -> Path:
    """tests/hosts/fmi{fmi}_host.c compiled to ``out`` with zig for ``glibc``; checked to link no libpython."""
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    source = HERE / "hosts" / f"fmi{fmi}_host.c"
    cmd = [*zig_cc(), "-target", f"x86_64-linux-gnu.{glibc}", "-O2", "-Wall", f"-I{headers}"]
    subprocess.run([*cmd, "-o", str(out), str(source), "-ldl"], check=True, capture_output=True, text=True, timeout=600)
    needed = subprocess.run(["readelf", "-d", str(out)], capture_output=True, text=True, timeout=60).stdout
    assert "libpython" not in needed
    return out


def glibc_versions(binary: Path) -> list[tuple[int, ...]]:
    """The GLIBC_x.y symbol versions ``binary`` needs (readelf -V), sorted."""
    text = subprocess.run(["readelf", "-V", str(binary)], capture_output=True, text=True, check=True, timeout=60).stdout
    return sorted({tuple(map(int, v.split("."))) for v in re.findall(r"Name: GLIBC_(\d+(?:\.\d+)+)", text)})


def stated_glibc_floor(md) -> tuple[int, ...]:
    """The glibc the FMU's model description states it needs (``glibc >= 2.3x``)."""
    found = re.search(r"glibc >= (\d+(?:\.\d+)+)", md.description or "")
    assert found, f"{md.coSimulation.modelIdentifier}: its description states no glibc floor"
    return tuple(map(int, found.group(1).split(".")))


# -- the checks of an FMU folder in a root (FMI 3.0 host) -------------------------------------------------


def here_and_there(root: Path, host: Path, args: list[str], binds: list[Path], env: dict | None = None):
    """``host`` with ``args`` here and in ``root``: the two CompletedProcesses, each asserted to exit 0."""
    here = subprocess.run([str(host), *args], capture_output=True, text=True, env=env or BARE_ENV, timeout=300)
    assert here.returncode == 0, f"here: {here.stderr[-2000:]}"
    there = in_root(root, [host, *args], [host, *binds], env=env)
    assert there.returncode == 0, f"in the root: rc {there.returncode}: {there.stderr[-2000:]}"
    return here, there


def check_one_fmu(root: Path, host: Path, fmu_dir: Path, md, stop: float = 1.0) -> None:
    """One FMU in ``host`` in the root gives the rows it gives here, bit for bit."""
    here, there = here_and_there(root, host, host_args(fmu_dir, md, stop), [fmu_dir])
    assert len(there.stdout.splitlines()) == round(stop / 1e-3) + 1
    assert there.stdout == here.stdout, f"{md.coSimulation.modelIdentifier}: other bits in the root"


def check_in_one_process(root: Path, host: Path, unzipped: dict, names: list[str], stop: float = 1.0) -> None:
    """The FMUs ``names`` of ``unzipped`` ({name: (folder, md)}) in one process of ``host`` in the root:
    the rows they give together here, bit for bit."""
    args = [a for name in names for a in host_args(*unzipped[name], stop)]
    here, there = here_and_there(root, host, args, [unzipped[n][0] for n in names])
    assert there.stdout == here.stdout, f"{names} in one process: other bits in the root"


def check_state_travels(root: Path, host: Path, fmu_dir: Path, md, state: Path, k: int = 300) -> None:
    """The FMU's state serialized here at step ``k`` (``FMI3_HOST_SAVE``) into ``state`` and resumed in the
    root (``FMI3_HOST_RESUME``): the rows from ``k`` on, bit for bit."""
    args = host_args(fmu_dir, md, 1.0)
    whole = subprocess.run(
        [str(host), *args],
        capture_output=True,
        text=True,
        env={**BARE_ENV, "FMI3_HOST_SAVE": f"{k}:{state}"},
        timeout=300,
    )
    assert whole.returncode == 0 and state.stat().st_size > 0, whole.stderr[-2000:]
    resumed = in_root(root, [host, *args], [host, fmu_dir, state], env={**BARE_ENV, "FMI3_HOST_RESUME": f"{k}:{state}"})
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert resumed.stdout.splitlines() == whole.stdout.splitlines()[k:], "resumed in the root: other bits"
