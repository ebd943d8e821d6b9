"""Opening an FMU for a run: safe extraction, its model description read and checked (FMI 2.0 or
3.0 co-simulation), and the simulator its version needs (``open_simulator``); ``FmuCache`` keeps
extracted FMUs for repeated runs in one process."""

from __future__ import annotations

import re
import shutil
import tempfile
from pathlib import Path

from fmpy import read_model_description

from .errors import SspError
from .fmi2 import Simulator2
from .fmi3 import Simulator3, check_description
from .simulator import Simulator, _folder_word
from .ssp.archive import check_model_description, safe_extract


def extract_and_read(fmu_path: Path, dest: Path, name: str, label: str):
    """Safely extract an FMU and read its model description (FMI 2.0 or 3.0 co-simulation), within
    the run's limits (``ssp.archive``); the binary it names must be a file inside the FMU."""
    safe_extract(fmu_path, dest, label)
    md_path = dest / "modelDescription.xml"
    try:
        data = md_path.read_bytes()
    except OSError:
        raise SspError(f"component {name!r}: the FMU has no modelDescription.xml", label) from None
    check_model_description(data, f"{label}: modelDescription.xml")
    try:
        md = read_model_description(str(md_path))
    except Exception as exc:  # noqa: BLE001 - fmpy raises several types
        raise SspError(f"component {name!r}: invalid modelDescription.xml: {exc}", label) from None
    check_fmu_description(md, f"component {name!r}", label)
    return md


#: FMI 2.0: the modelIdentifier is a C name (it names the binary and prefixes its functions)
_C_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def check_fmu_description(md, what: str, label: str) -> None:
    """Co-simulation, FMI 2.0 or 3.0 (``fmi3.check_description``), and a modelIdentifier that is a C
    name (never a path out of the FMU)."""
    if md.fmiVersion.startswith("3."):
        check_description(md, what, label)
    elif not md.fmiVersion.startswith("2."):
        raise SspError(f"{what}: FMI {md.fmiVersion} is not supported (2.0 and 3.0 are)", label)
    if md.coSimulation is None:
        raise SspError(f"{what}: the FMU does not support co-simulation", label)
    identifier = md.coSimulation.modelIdentifier or ""
    if not _C_NAME.fullmatch(identifier):
        raise SspError(
            f"{what}: modelIdentifier {identifier!r} is not a C identifier (FMI 2.0, 2.2.1); it names the FMU's "
            "binary, so it could point outside the FMU",
            label,
        )


def open_simulator(name: str, fmu_path: Path, source_label: str, cache: FmuCache | None = None) -> Simulator:
    """The simulator of component ``name``'s FMU: a ``Simulator2`` for FMI 2.0, a ``Simulator3`` for
    FMI 3.0; extracted into a folder of its own (removed when it closes), or taken from ``cache``."""
    if cache is not None:
        unzip_dir, md = cache.get(Path(fmu_path), name, source_label)
    else:
        unzip_dir = Path(tempfile.mkdtemp(prefix=f"sspmaster_{_folder_word(name)}_"))
        try:
            md = extract_and_read(Path(fmu_path), unzip_dir, name, source_label)
        except BaseException:
            shutil.rmtree(unzip_dir, ignore_errors=True)
            raise
    kind = Simulator3 if md.fmiVersion.startswith("3.") else Simulator2
    return kind(name, fmu_path, source_label, unzip_dir, md, cache)


class FmuCache:
    """Extracted FMUs kept for repeated runs (one extraction per FMU file per process)."""

    def __init__(self) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="sspmaster_cache_"))
        self.entries: dict[tuple, tuple[Path, object]] = {}

    def get(self, fmu_path: Path, name: str, label: str):
        st = fmu_path.stat()
        key = (str(fmu_path.resolve()), st.st_size, st.st_mtime_ns)
        if key not in self.entries:
            dest = self.root / f"{len(self.entries)}_{fmu_path.stem}"
            self.entries[key] = (dest, extract_and_read(fmu_path, dest, name, label))
        return self.entries[key]

    def close(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)
        self.entries.clear()
