"""Misuse of the FMUs must not take the host down: each scenario runs in a child interpreter, so a crash fails
the test instead of killing pytest, and reports statuses and the FMU's log messages back as JSON."""

from __future__ import annotations

import pytest
from fmu_support import discrete_controller, plant, run_child
from quadhinf.fmu import export_controller, export_plant

ERROR = 3

PRELUDE = r"""
import ctypes, gc, json, math, os, pathlib, sys
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.logging import addLoggerProxy

FMU = sys.argv[1]
MD = read_model_description(FMU)
IDENT = MD.coSimulation.modelIdentifier
MESSAGES = []

def _log(env, name, status, category, message):
    MESSAGES.append([status, category.decode(), message.decode()])

CALLBACKS = fmi2CallbackFunctions()
CALLBACKS.logger = fmi2CallbackLoggerTYPE(_log)
addLoggerProxy(ctypes.byref(CALLBACKS))
UNZIPPED = extract(FMU)

def load(unzipped=None, name=None):
    f = FMU2Slave(guid=MD.guid, unzipDirectory=unzipped or UNZIPPED, modelIdentifier=IDENT, instanceName=name)
    f.instantiate(callbacks=CALLBACKS)
    return f

def init(f):
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()

def status(fn, *args, **kw):
    try:
        fn(*args, **kw)
        return 0
    except FMICallException as e:
        return e.status

def rss():
    gc.collect()
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

def done(**result):
    result["messages"] = MESSAGES
    print(json.dumps(result))
"""


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("fmu misuse")
    return {
        "controller": str(export_controller(discrete_controller(), d / "ctrl.fmu", name="Ctrl")),
        "plant": str(export_plant(plant(), d / "plant.fmu", name="Plant")),
    }


def child(fmu: str, body: str) -> dict:
    return run_child(PRELUDE + body, fmu)


def logged(res: dict, text: str) -> bool:
    return any(text in m[2] for m in res["messages"])


def test_do_step_before_initialisation_is_refused_and_reset_recovers(fmus):
    res = child(fmus["controller"], """
f = load()
s_step = status(f.doStep, 0.0, 1e-3)
s_after = status(f.enterInitializationMode)   # the instance is in the error state now
s_reset = status(f.reset)
init(f)
f.setReal([0], [1.0])
u0 = f.getReal([2])[0]
s_ok = status(f.doStep, 0.0, 1e-3)
f.terminate(); f.freeInstance()
done(s_step=s_step, s_after=s_after, s_reset=s_reset, s_ok=s_ok, u0=u0)
""")
    assert (res["s_step"], res["s_after"], res["s_reset"], res["s_ok"]) == (ERROR, ERROR, 0, 0)
    assert logged(res, "fmi2DoStep is not allowed in state 'instantiated'")
    assert logged(res, "not allowed in state 'error'")
    assert res["u0"] != 0.0


def test_set_real_in_a_forbidden_state_or_on_an_output(fmus):
    res = child(fmus["controller"], """
f = load()
init(f)
s_output = status(f.setReal, [2], [1.0])
f.reset(); init(f)
f.setReal([0], [0.25])
f.doStep(0.0, 1e-3)
f.terminate()
s_term = status(f.setReal, [0], [1.0])
r_after = f.getReal([0])[0]          # reading stays allowed in the error state
s_unknown = status(f.getReal, [99])
f.freeInstance()
done(s_output=s_output, s_term=s_term, r_after=r_after, s_unknown=s_unknown)
""")
    assert (res["s_output"], res["s_term"], res["s_unknown"]) == (ERROR, ERROR, ERROR)
    assert res["r_after"] == 0.25
    assert logged(res, "'command' (value reference 2) is an output")
    assert logged(res, "fmi2SetReal is not allowed in state 'terminated'")
    assert logged(res, "unknown Real value reference 99")


@pytest.mark.parametrize("bad", ["math.nan", "math.inf"])
def test_non_finite_inputs_are_refused_and_not_applied(fmus, bad):
    res = child(fmus["plant"], f"""
f = load()
init(f)
f.setReal([0, 1], [0.5, 0.1])
s_bad = status(f.setReal, [0, 1], [2.0, {bad}])
kept = f.getReal([0, 1])
s_step = status(f.doStep, 0.0, 1e-3)
s_reset = status(f.reset)
init(f)
s_ok = status(f.doStep, 0.0, 1e-3)
y = f.getReal([2])[0]
f.terminate(); f.freeInstance()
done(s_bad=s_bad, kept=kept, s_step=s_step, s_reset=s_reset, s_ok=s_ok, y=y)
""")
    assert (res["s_bad"], res["s_step"], res["s_reset"], res["s_ok"]) == (ERROR, ERROR, 0, 0)
    assert res["kept"] == [0.5, 0.1]  # neither value of the rejected call was applied
    assert logged(res, "'disturbance' (value reference 1) set to") and logged(res, "inputs must be finite")
    assert res["y"] == 0.0


def test_two_instances_in_one_process_are_independent(fmus):
    res = child(fmus["controller"], """
a, b = load(name="a"), load(name="b")
init(a); init(b)
ua, ub = [], []
for k in range(200):
    a.setReal([0, 1], [1.0, 0.01 * k])
    b.setReal([0, 1], [0.5, 0.005 * k])
    ua.append(a.getReal([2])[0]); ub.append(b.getReal([2])[0])
    a.doStep(k * 1e-3, 1e-3)             # interleaved calls: any shared state would mix the two runs
    b.doStep(k * 1e-3, 1e-3)
a.terminate(); a.freeInstance()
b.setReal([0, 1], [0.5, 0.0])
alive = status(b.doStep, 0.2, 1e-3) == 0 and math.isfinite(b.getReal([2])[0])   # b unaffected by freeing a
b.terminate(); b.freeInstance()
done(ua=ua, ub=ub, alive=alive)
""")
    # b's inputs are exactly half of a's, and halving is exact in binary floating point
    assert res["ub"] == [0.5 * u for u in res["ua"]]
    assert max(abs(u) for u in res["ua"]) > 1.0
    assert res["alive"] is True


def test_thousands_of_instantiate_free_cycles_do_not_grow_memory(fmus):
    res = child(fmus["controller"], """
f = FMU2Slave(guid=MD.guid, unzipDirectory=UNZIPPED, modelIdentifier=IDENT)
uri = pathlib.Path(UNZIPPED, "resources").as_uri().encode()
state = ctypes.c_void_p()

def cycle():
    c = f.fmi2Instantiate(b"cycle", 1, MD.guid.encode(), uri, ctypes.byref(CALLBACKS), 0, 0)
    f.component = c
    init(f)
    f.setReal([0, 1], [1.0, 0.2])
    f.doStep(0.0, 5e-3)
    f.fmi2GetFMUstate(c, ctypes.byref(state))   # never freed: fmi2FreeInstance must release it
    state.value = None
    f.terminate()
    f.fmi2FreeInstance(c)

for _ in range(300):
    cycle()
before = rss()
for _ in range(4000):
    cycle()
after = rss()
# load and dlclose the library over and over too (fmpy's freeInstance unloads it)
for _ in range(100):
    g = load()
    init(g)
    g.doStep(0.0, 1e-3)
    g.terminate()
    g.freeInstance()
done(before=before, after=after, after_reload=rss())
""")
    # a leak of even the instance struct (well over 500 bytes) would add more than 2 MB over 4000 cycles
    assert res["after"] - res["before"] < 1_000_000, res
    assert res["after_reload"] - res["after"] < 4_000_000, res


def test_unzip_directory_with_spaces_and_unicode(fmus, tmp_path):
    target = tmp_path / "unzip dir with spaces" / "é x"
    res = child(fmus["plant"], f"""
d = str(extract(FMU, unzipdir={str(target)!r}))
f = load(d)
init(f)
f.setReal([0], [1.0])
for k in range(10):
    f.doStep(k * 1e-3, 1e-3)
y_encoded = f.getReal([2])[0]
f.terminate(); f.freeInstance()
# the same directory given unencoded, as some importers do, and with a localhost authority
lib = ctypes.CDLL(os.path.join(d, "binaries", "linux64", IDENT + ".so"))
lib.fmi2Instantiate.restype = ctypes.c_void_p
ok = []
for uri in ["file://" + d + "/resources", "file://localhost" + d + "/resources/"]:
    c = lib.fmi2Instantiate(b"raw", 1, MD.guid.encode(), uri.encode(), ctypes.byref(CALLBACKS), 0, 0)
    ok.append(bool(c))
    lib.fmi2FreeInstance(ctypes.c_void_p(c))
done(y=y_encoded, ok=ok)
""")
    assert res["y"] > 0.0 and res["ok"] == [True, True]


def test_bad_instantiation_returns_null_with_a_reason(fmus, tmp_path):
    res = child(fmus["controller"], f"""
lib = ctypes.CDLL(os.path.join(UNZIPPED, "binaries", "linux64", IDENT + ".so"))
lib.fmi2Instantiate.restype = ctypes.c_void_p
uri = pathlib.Path(UNZIPPED, "resources").as_uri().encode()
def inst(kind=1, guid=MD.guid.encode(), loc=uri, name=b"x", cb=ctypes.byref(CALLBACKS)):
    return lib.fmi2Instantiate(name, kind, guid, loc, cb, 0, 0)
results = {{
    "guid": inst(guid=b"{{not-the-guid}}"),
    "me": inst(kind=0),
    "no_resources": inst(loc=pathlib.Path({str(tmp_path)!r}).as_uri().encode()),
    "http": inst(loc=b"http://example.invalid/resources"),
    "null_location": inst(loc=None),
    "null_name": inst(name=None),
    "null_callbacks_bad_guid": inst(guid=b"x", cb=None),
}}
c = inst(cb=None)                         # no callbacks at all still works, silently
lib.fmi2FreeInstance(ctypes.c_void_p(c))
done(results=results, null_callbacks_ok=bool(c))
""")
    assert all(v is None for v in res["results"].values()), res["results"]
    assert res["null_callbacks_ok"]
    for text in ["GUID mismatch", "supports co-simulation only", "cannot read", "must be a file URI",
                 "fmuResourceLocation is NULL", "instanceName is NULL"]:
        assert logged(res, text), text


def test_null_stale_and_foreign_handles_are_refused_without_crashing(fmus):
    res = child(fmus["controller"], """
lib = ctypes.CDLL(os.path.join(UNZIPPED, "binaries", "linux64", IDENT + ".so"))
lib.fmi2Instantiate.restype = ctypes.c_void_p
lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
lib.fmi2GetReal.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
lib.fmi2SetReal.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
lib.fmi2Reset.argtypes = [ctypes.c_void_p]
lib.fmi2GetVersion.restype = ctypes.c_char_p
lib.fmi2FreeInstance(None)
s_null = lib.fmi2DoStep(None, 0.0, 1e-3, 1)
vr = (ctypes.c_uint * 1)(2)
out = (ctypes.c_double * 1)()
s_foreign = lib.fmi2GetReal(ctypes.addressof(out), vr, 1, out)
c = lib.fmi2Instantiate(b"x", 1, MD.guid.encode(), pathlib.Path(UNZIPPED, "resources").as_uri().encode(),
                        ctypes.byref(CALLBACKS), 0, 0)
lib.fmi2FreeInstance(c)
lib.fmi2FreeInstance(c)                  # double free: ignored
s_stale = lib.fmi2Reset(c)
c2 = lib.fmi2Instantiate(b"y", 1, MD.guid.encode(), pathlib.Path(UNZIPPED, "resources").as_uri().encode(),
                         ctypes.byref(CALLBACKS), 0, 0)
s_null_array = lib.fmi2SetReal(c2, None, 1, out)
lib.fmi2FreeInstance(c2)
done(s_null=s_null, s_foreign=s_foreign, s_stale=s_stale, s_null_array=s_null_array,
     version=lib.fmi2GetVersion().decode())
""")
    assert (res["s_null"], res["s_foreign"], res["s_stale"], res["s_null_array"]) == (ERROR,) * 4
    assert res["version"] == "2.0"
    assert logged(res, "vr is NULL")


def test_steps_must_be_positive_points_must_match_and_stop_time_holds(fmus):
    res = child(fmus["controller"], """
f = load()
init(f)
f.setReal([0, 1], [1.0, 0.3])
s_five = status(f.doStep, 0.0, 5e-3)
u_five = f.getReal([2])[0]
s_point = status(f.doStep, 0.0, 1e-3)          # the FMU is at 5 ms now
f.reset(); init(f); f.setReal([0, 1], [1.0, 0.3])
for k in range(5):
    f.doStep(k * 1e-3, 1e-3)
u_ones = f.getReal([2])[0]
s_zero = status(f.doStep, 5e-3, 0.0)
f.reset(); init(f)
s_negative = status(f.doStep, 0.0, -1e-3)
f.reset()
f.setupExperiment(startTime=0.0, stopTime=2.5e-3); f.enterInitializationMode(); f.exitInitializationMode()
s_ok = status(f.doStep, 0.0, 1.5e-3)
s_past = status(f.doStep, 1.5e-3, 1.5e-3)
f.reset()
f.setupExperiment(startTime=0.0, stopTime=2.5e-3); f.enterInitializationMode(); f.exitInitializationMode()
f.doStep(0.0, 1.5e-3)
s_to_stop = status(f.doStep, 1.5e-3, 1e-3)
f.freeInstance()
done(s_five=s_five, s_point=s_point, s_zero=s_zero, s_negative=s_negative, u_five=u_five, u_ones=u_ones,
     s_ok=s_ok, s_past=s_past, s_to_stop=s_to_stop)
""")
    assert (res["s_five"], res["s_point"], res["s_zero"], res["s_negative"]) == (0, ERROR, ERROR, ERROR)
    assert (res["s_ok"], res["s_past"], res["s_to_stop"]) == (0, ERROR, 0)
    assert res["u_five"] == res["u_ones"]  # one 5-tick step is five 1-tick steps, bit for bit
    assert logged(res, "communicationStepSize must be positive and finite, got 0")
    assert logged(res, "currentCommunicationPoint is 0 s but the FMU is at 0.005 s")
    assert logged(res, "past stopTime")


def test_fmu_state_save_restore_and_serialize(fmus):
    res = child(fmus["plant"], """
def run(f, n, t0):
    ys = []
    for k in range(n):
        f.setReal([0, 1], [math.sin(0.01 * (t0 + k)), 0.1])
        f.doStep((t0 + k) * 1e-3, 1e-3)
        ys.append(f.getReal([2])[0])
    return ys
f = load()
init(f)
run(f, 30, 0)
s = f.getFMUstate()
y1 = run(f, 40, 30)
f.setFMUstate(s)
y2 = run(f, 40, 30)
blob = f.serializeFMUstate(s)
f.freeFMUstate(s)
s_freed = status(f.setFMUstate, s)           # a freed state is refused
g = load(name="g")
g.setupExperiment(startTime=0.0); g.enterInitializationMode()
s2 = g.deSerializeFMUstate(blob)
g.setFMUstate(s2)                            # restores the step-complete state and time too
y3 = run(g, 40, 30)
s_garbage = status(g.deSerializeFMUstate, bytes(len(blob)))
done(y1=y1, y2=y2, y3=y3, s_freed=s_freed, s_garbage=s_garbage, size=len(blob))
""")
    assert res["y1"] == res["y2"] == res["y3"]
    assert (res["s_freed"], res["s_garbage"]) == (ERROR, ERROR)
    assert logged(res, "unknown FMU state") and logged(res, "bad header")


def test_unsupported_functions_and_bad_log_categories_fail_with_a_reason(fmus):
    res = child(fmus["controller"], """
f = load()
init(f)
s_dd = status(f.getDirectionalDerivative, [2], [0], [1.0])
f.reset(); init(f)
s_cat = status(f.setDebugLogging, True, ["logNoSuchThing"])
f.reset(); init(f)
s_log = status(f.setDebugLogging, True, ["logCalls"])
f.doStep(0.0, 1e-3)
f.terminate(); f.freeInstance()
done(s_dd=s_dd, s_cat=s_cat, s_log=s_log)
""")
    assert (res["s_dd"], res["s_cat"], res["s_log"]) == (ERROR, ERROR, 0)
    assert logged(res, "providesDirectionalDerivative")
    assert logged(res, "unknown log category \"logNoSuchThing\"")
    assert any(m[1] == "logCalls" and m[2] == "fmi2DoStep" for m in res["messages"])


def test_unloading_while_the_calling_thread_lives_on(fmus):
    # A thread uses the FMU (errors included, so the panic-free error paths run), fmpy dlcloses the library, and
    # only then does the thread exit: thread-local destructors in an unmapped library would crash here.
    res = child(fmus["controller"], """
import threading
out = {}
def work():
    for _ in range(20):
        f = load()
        out["s"] = status(f.doStep, 0.0, 1e-3)
        f.reset(); init(f); f.doStep(0.0, 1e-3)
        f.terminate(); f.freeInstance()      # fmi2FreeInstance, then dlclose
    out["alive"] = sum(range(1000))           # the thread outlives the unload
threads = [threading.Thread(target=work) for _ in range(2)]
for t in threads: t.start()
for t in threads: t.join()
done(**out)
""")
    assert res["s"] == ERROR and res["alive"] == 499500
