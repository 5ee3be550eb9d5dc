"""A native FMI 2.0 co-simulation engine FMU, compiled with gcc in the test, that can misbehave.

The same variables as the toy engine of ``tests/thermal/test_fmu_ice.py`` (``FMU_SOURCE``:
inputs speed, trq_req, t_cool; outputs trq, mf_fuel, t_exh, gear; parameter full_load), so
the toy's mapping ``GOOD`` fits it; the same laws: torque = min(demand, full load), fuel =
P / (eta LHV), exhaust 600 K + 2 K per N m. ``build_native_fmu(dest, fault, where)`` makes
one whose library, at ``where`` (``load``: a library constructor, run when it is loaded;
``instantiate``: fmi2Instantiate; ``dostep``: fmi2DoStep), does ``fault``:

- ``segv``: writes through a null pointer (killed by SIGSEGV);
- ``abort``: calls abort() (SIGABRT);
- ``hang``: sleeps forever;
- ``exit``: exits the process with status 3;
- ``""``: nothing, a well-behaved FMU.

Nothing binary is committed: the C source is here and gcc builds it per test session.
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

FAULTS = ("", "segv", "abort", "hang", "exit")
PLACES = ("load", "instantiate", "dostep")
MODEL_ID = "NativeEngine"
GUID = "{5d0b7a36-4bd0-4f0b-9a44-0c3e2b1f7e11}"

C_SOURCE = r"""
#include <signal.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef int fmi2Status; /* fmi2OK = 0, fmi2Error = 3 */

#define ETA 0.30
#define LHV 43.0e6
#define NVARS 8 /* speed trq_req t_cool trq mf_fuel t_exh gear full_load */

typedef struct { double v[NVARS]; } Engine;

/* read at run time: the compiler cannot know it is null and drop the write */
static volatile unsigned long bad_address = 0;

static void misbehave(void) {
#if FAULT_SEGV
    *(volatile int *)bad_address = 1;
#elif FAULT_ABORT
    abort();
#elif FAULT_HANG
    for (;;) pause();
#elif FAULT_EXIT
    _exit(3);
#endif
}

#if AT_LOAD
__attribute__((constructor)) static void on_load(void) { misbehave(); }
#endif

const char *fmi2GetTypesPlatform(void) { return "default"; }
const char *fmi2GetVersion(void) { return "2.0"; }
fmi2Status fmi2SetDebugLogging() { return 0; }

fmi2Component fmi2Instantiate(fmi2String name, int type, fmi2String guid,
                              fmi2String resources, const void *callbacks,
                              fmi2Boolean visible, fmi2Boolean logging) {
#if AT_INSTANTIATE
    misbehave();
#endif
    Engine *e = calloc(1, sizeof(Engine));
    e->v[2] = 300.0;
    e->v[5] = 300.0;
    e->v[7] = 250.0;
    return e;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment() { return 0; }
fmi2Status fmi2EnterInitializationMode() { return 0; }
fmi2Status fmi2ExitInitializationMode() { return 0; }
fmi2Status fmi2Terminate() { return 0; }
fmi2Status fmi2Reset() { return 0; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       fmi2Real value[]) {
    Engine *e = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVARS) return 3;
        value[i] = e->v[vr[i]];
    }
    return 0;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real value[]) {
    Engine *e = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVARS) return 3;
        e->v[vr[i]] = value[i];
    }
    return 0;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer value[]) {
    for (size_t i = 0; i < n; i++) value[i] = 0;
    return 0;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set) {
#if AT_DOSTEP
    misbehave();
#endif
    Engine *e = c;
    double trq = e->v[1] < e->v[7] ? e->v[1] : e->v[7];
    double p = trq * e->v[0];
    e->v[3] = trq;
    e->v[4] = (p > 0.0 ? p : 0.0) / (ETA * LHV);
    e->v[5] = 600.0 + 2.0 * (trq > 0.0 ? trq : 0.0);
    return 0;
}

/* the rest of the FMI 2 co-simulation API: fmpy resolves every function when it loads */
#define UNSUPPORTED(name) fmi2Status name() { return 3; }
UNSUPPORTED(fmi2GetBoolean) UNSUPPORTED(fmi2GetString) UNSUPPORTED(fmi2SetInteger)
UNSUPPORTED(fmi2SetBoolean) UNSUPPORTED(fmi2SetString) UNSUPPORTED(fmi2GetFMUstate)
UNSUPPORTED(fmi2SetFMUstate) UNSUPPORTED(fmi2FreeFMUstate)
UNSUPPORTED(fmi2SerializedFMUstateSize) UNSUPPORTED(fmi2SerializeFMUstate)
UNSUPPORTED(fmi2DeSerializeFMUstate) UNSUPPORTED(fmi2GetDirectionalDerivative)
UNSUPPORTED(fmi2SetRealInputDerivatives) UNSUPPORTED(fmi2GetRealOutputDerivatives)
UNSUPPORTED(fmi2CancelStep) UNSUPPORTED(fmi2GetStatus) UNSUPPORTED(fmi2GetRealStatus)
UNSUPPORTED(fmi2GetIntegerStatus) UNSUPPORTED(fmi2GetBooleanStatus)
UNSUPPORTED(fmi2GetStringStatus)
"""


def _variable(name: str, vr: int, causality: str, body: str, variability: str = "") -> str:
    var = f' variability="{variability}"' if variability else ""
    return (f'<ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}"{var}>'
            f"{body}</ScalarVariable>")


MODEL_DESCRIPTION = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{MODEL_ID}" guid="{GUID}"
  generationTool="hevbench tests" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="{MODEL_ID}" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    {_variable("speed", 0, "input", '<Real start="0"/>')}
    {_variable("trq_req", 1, "input", '<Real start="0"/>')}
    {_variable("t_cool", 2, "input", '<Real start="300"/>')}
    {_variable("trq", 3, "output", "<Real/>")}
    {_variable("mf_fuel", 4, "output", "<Real/>")}
    {_variable("t_exh", 5, "output", "<Real/>")}
    {_variable("gear", 6, "output", "<Integer/>", "discrete")}
    {_variable("full_load", 7, "parameter", '<Real start="250"/>', "tunable")}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="4"/><Unknown index="5"/><Unknown index="6"/><Unknown index="7"/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


def build_native_fmu(dest: Path, fault: str = "", where: str = "instantiate") -> bytes:
    """Compile the engine with ``fault`` at ``where`` (module docstring) into
    ``dest/NativeEngine-<fault>-<where>.fmu``; its bytes."""
    assert fault in FAULTS and where in PLACES, (fault, where)
    gcc = shutil.which("gcc")
    assert gcc is not None, "gcc is needed to build the native test FMU"
    tag = f"{fault or 'good'}-{where}"
    work = dest / f"native-{tag}"
    work.mkdir(parents=True, exist_ok=True)
    src = work / "engine.c"
    src.write_text(C_SOURCE)
    lib = work / f"{MODEL_ID}.so"
    flags = [f"-DFAULT_{fault.upper()}=1"] if fault else []
    flags += [f"-DAT_{where.upper()}=1"]
    subprocess.run([gcc, "-shared", "-fPIC", "-O0", "-w", *flags, "-o", str(lib), str(src)],
                   check=True, capture_output=True, timeout=120)
    fmu = dest / f"{MODEL_ID}-{tag}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", MODEL_DESCRIPTION)
        z.write(lib, f"binaries/linux64/{MODEL_ID}.so")
    return fmu.read_bytes()
