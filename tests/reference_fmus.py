"""Every FMI 3.0 Reference FMU with co-simulation: our master against fmpy.simulate_fmu (same grid).

Not collected by pytest: the Modelica Reference FMUs are not on PyPI, so a clean machine cannot get
them (CI installs only what the README's commands do).  A developer builds them and runs this:

    git clone https://github.com/modelica/Reference-FMUs && cd Reference-FMUs
    sed -i 's/-Werror//' CMakeLists.txt   # GCC 12+: Resource/model.c's strncpy warning stops the build
    cmake -B b3 -DFMI_VERSION=3 -DCMAKE_BUILD_TYPE=Release && cmake --build b3
    python tests/reference_fmus.py Reference-FMUs/b3/fmus

Each FMU runs its DefaultExperiment (at most 10 s) with its step size (else 1/500 of the span) in
our master and in fmpy; every output fmpy returns numerically is compared, column by column.
An FMU without co-simulation (Clocks: scheduled execution only) must be refused by name.
"""

import csv
import sys
import tempfile
from pathlib import Path

import numpy as np
from fmpy import read_model_description, simulate_fmu

from ftq_fmu.errors import FtqError
from sspmaster.run import open_model, run_system

folder = Path(sys.argv[1])
for fmu in sorted(folder.glob("*.fmu")):
    md = read_model_description(str(fmu))
    name = fmu.stem
    if md.coSimulation is None:
        try:
            with open_model(fmu) as system:
                pass
            print(f"{name}: NOT REFUSED")
        except FtqError as exc:
            print(f"{name}: refused: {exc}")
        continue
    de = md.defaultExperiment
    stop = min(float(de.stopTime) if de and de.stopTime else 1.0, 10.0)  # Roberts: 1e8 s
    step = float(de.stepSize) if de and de.stepSize else stop / 500
    t0 = float(de.startTime) if de and de.startTime else 0.0
    stop = t0 + round((stop - t0) / step) * step
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "o.csv"
        try:
            with open_model(fmu) as system:
                res = run_system(system, output=out, variables="all", start=t0, stop=stop, step=step)
        except FtqError as exc:
            print(f"{name}: our master failed: {exc}")
            continue
        rows = list(csv.DictReader(open(out)))
    ref = simulate_fmu(str(fmu), start_time=t0, stop_time=stop, output_interval=step)
    worst, compared, skipped = 0.0, 0, []
    for col in ref.dtype.names:
        if col == "time":
            continue
        key = f"{name}.{col}"
        ours_cols = [k for k in rows[0] if k == key or k.startswith(key + "[")]
        if not ours_cols:
            skipped.append(col)
            continue
        theirs = np.asarray(ref[col])
        if theirs.ndim == 1:
            theirs = theirs[:, None]
        theirs = theirs.reshape(len(ref), -1)
        for j, k in enumerate(ours_cols):
            raw = [r[k] for r in rows]
            try:
                ours = np.array([float(v) if v not in ("True", "False") else float(v == "True") for v in raw])
            except ValueError:
                skipped.append(k)
                continue
            n = min(len(ours), len(theirs))
            d = np.abs(ours[:n] - theirs[:n, j].astype(float))
            worst = max(worst, float(np.nanmax(d)) if n else 0.0)
            compared += 1
    print(
        f"{name}: {len(rows)} rows (fmpy {len(ref)}), {compared} columns compared, largest difference {worst:.3g}"
        + (f"; not compared: {skipped}" if skipped else "")
        + (f"; stopped by {res.stopped_by}" if res.stopped_by else "")
    )


def feedthrough_chain(fmu: Path) -> None:
    """Two Feedthrough instances in one SSP: every type's output of ``a`` feeds ``b``'s input of that type
    (Float32 ... UInt64, Boolean, String, Binary, Enumeration); ``a``'s inputs are set from the command
    line.  Jacobi: ``b``'s outputs at t_{k+1} are ``a``'s at t_k."""
    types = ["Float32_continuous", "Float64_continuous", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32"]
    types += ["Int64", "UInt64", "Boolean", "String", "Binary", "Enumeration"]
    ssd = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
        'version="1.0" name="chain"><ssd:System name="chain"><ssd:Elements>',
    ]
    for c, kind in (("a", "output"), ("b", "input")):
        ssd.append(f'<ssd:Component name="{c}" source="resources/Feedthrough.fmu"><ssd:Connectors>')
        ssd += [f'<ssd:Connector name="{t}_{kind}" kind="{kind}"/>' for t in types]
        ssd.append("</ssd:Connectors></ssd:Component>")
    ssd.append("</ssd:Elements><ssd:Connections>")
    for t in types:
        ssd.append(
            f'<ssd:Connection startElement="a" startConnector="{t}_output" endElement="b" endConnector="{t}_input"/>'
        )
    ssd.append(
        '</ssd:Connections></ssd:System><ssd:DefaultExperiment startTime="0" stopTime="0.01"/>'
        "</ssd:SystemStructureDescription>"
    )
    values = {
        "Float32_continuous_input": 0.1,
        "Float64_continuous_input": 0.3,
        "Int8_input": -7,
        "UInt8_input": 200,
        "Int16_input": -30000,
        "UInt16_input": 60000,
        "Int32_input": -(2**31),
        "UInt32_input": 2**32 - 1,
        "Int64_input": -(2**63),
        "UInt64_input": 2**63 - 1,
        "Boolean_input": True,
        "String_input": "héllo",
        "Binary_input": "c0ffee",
        "Enumeration_input": 2,
    }
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "chain"
        (root / "resources").mkdir(parents=True)
        (root / "SystemStructure.ssd").write_text("\n".join(ssd))
        (root / "resources" / "Feedthrough.fmu").write_bytes(fmu.read_bytes())
        out = Path(tmp) / "chain.csv"
        with open_model(root) as system:
            run_system(
                system,
                output=out,
                variables="all",
                stop=0.01,
                step=1e-3,
                parameters={f"a.{k}": v for k, v in values.items()},
            )
        rows = list(csv.DictReader(open(out)))
    bad = [t for t in types for r0, r1 in zip(rows, rows[1:]) if r1[f"b.{t}_output"] != r0[f"a.{t}_output"]]
    last = rows[-1]
    print(
        f"Feedthrough chain (SSP, two instances, {len(types)} types): b follows a one step late: "
        f"{'yes' if not bad else 'NO ' + str(sorted(set(bad)))}; b at the end: "
        + ", ".join(
            f"{t}={last['b.' + t + '_output']}" for t in ("UInt64", "Int32", "String", "Binary", "Float32_continuous")
        )
    )


if (folder / "Feedthrough.fmu").is_file():
    feedthrough_chain(folder / "Feedthrough.fmu")
