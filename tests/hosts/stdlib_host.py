"""A Python FMI 2.0 Co-Simulation host on the standard library alone (ctypes): no numpy, no fmpy.

    python -I -S stdlib_host.py (<unzipped FMU dir> <modelIdentifier> <guid> <step> <stop> <vr,vr,...>)...

The arguments and the CSV it prints are those of ``fmi2_host.c`` (every FMU instantiated first, then
stepped together with the first FMU's step; time, then each FMU's Real variables, as float hex so
that a comparison is exact).  The FMUs run in this process's interpreter, whatever its version.
Exit codes as fmi2_host: 0 ok, 2 usage, 3 load failure, 4 instantiate returned NULL, 5 a call
failed.  At the end it prints to stderr which modules the FMUs made this process import.
"""

import ctypes
import sys

# the logger is variadic; on x86-64 the first variadic argument arrives where a sixth would
LOGGER = ctypes.CFUNCTYPE(
    None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p
)


class Callbacks(ctypes.Structure):
    _fields_ = [
        ("logger", LOGGER),
        ("allocateMemory", ctypes.c_void_p),
        ("freeMemory", ctypes.c_void_p),
        ("stepFinished", ctypes.c_void_p),
        ("componentEnvironment", ctypes.c_void_p),
    ]


@LOGGER
def log(env, name, status, category, message, first):
    text = message.decode(errors="replace")
    if text == "%s":  # how the ftq-fmu loader passes its messages
        text = ctypes.cast(first, ctypes.c_char_p).value.decode(errors="replace")
    print(f"[{(name or b'?').decode()}] status {status} {(category or b'').decode()}: {text}", file=sys.stderr)


def main(argv):
    if len(argv) < 6 or len(argv) % 6:
        print(__doc__, file=sys.stderr)
        return 2
    libc = ctypes.CDLL(None)
    callbacks = Callbacks(log, ctypes.cast(libc.calloc, ctypes.c_void_p), ctypes.cast(libc.free, ctypes.c_void_p))
    step, stop = float(argv[3]), float(argv[4])
    before = set(sys.modules)
    fmus = []
    for i in range(0, len(argv), 6):
        folder, model, guid, _, _, vrs = argv[i : i + 6]
        try:
            lib = ctypes.CDLL(f"{folder}/binaries/linux64/{model}.so", mode=ctypes.RTLD_LOCAL)
        except OSError as exc:
            print(f"Failed to load shared library: {exc}", file=sys.stderr)
            return 3
        lib.fmi2Instantiate.restype = ctypes.c_void_p
        lib.fmi2Instantiate.argtypes = [
            ctypes.c_char_p,
            ctypes.c_int,
            ctypes.c_char_p,
            ctypes.c_char_p,
            ctypes.POINTER(Callbacks),
            ctypes.c_int,
            ctypes.c_int,
        ]
        lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        lib.fmi2SetupExperiment.argtypes = [
            ctypes.c_void_p,
            ctypes.c_int,
            ctypes.c_double,
            ctypes.c_double,
            ctypes.c_int,
            ctypes.c_double,
        ]
        for name in (
            "fmi2EnterInitializationMode",
            "fmi2ExitInitializationMode",
            "fmi2Terminate",
            "fmi2FreeInstance",
            "fmi2GetReal",
        ):
            getattr(lib, name).argtypes = [ctypes.c_void_p] + (
                [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p] if name == "fmi2GetReal" else []
            )
        c = lib.fmi2Instantiate(
            f"host{len(fmus)}".encode(),
            1,
            guid.encode(),
            f"file://{folder}/resources".encode(),
            ctypes.byref(callbacks),
            0,
            0,
        )
        if not c:
            print("fmi2Instantiate returned NULL", file=sys.stderr)
            return 4
        refs = [int(v) for v in vrs.split(",")]
        ok = (
            lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 1, stop) <= 1
            and lib.fmi2EnterInitializationMode(c) <= 1
            and lib.fmi2ExitInitializationMode(c) <= 1
        )
        if not ok:
            print(f"initialising {model} failed", file=sys.stderr)
            return 5
        fmus.append((lib, c, (ctypes.c_uint * len(refs))(*refs), (ctypes.c_double * len(refs))()))
    steps = int(stop / step + 0.5)
    for k in range(steps + 1):
        t = k * step
        row = [t.hex()]
        for lib, c, refs, values in fmus:
            if lib.fmi2GetReal(c, refs, len(refs), values) > 1:
                print("fmi2GetReal failed", file=sys.stderr)
                return 5
            row += [v.hex() for v in values]
        print(",".join(row))
        if k < steps:
            for lib, c, _, _ in fmus:
                if lib.fmi2DoStep(c, t, (k + 1) * step - t, 1) > 1:
                    print("fmi2DoStep failed", file=sys.stderr)
                    return 5
    for lib, c, _, _ in fmus:
        lib.fmi2Terminate(c)
        lib.fmi2FreeInstance(c)
    print("imported: " + " ".join(sorted(set(sys.modules) - before)), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
