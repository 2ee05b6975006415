"""Compiled derivatives of a System's smooth NLP parts: generated, compiled, cached, loaded.

symbolic.py writes the rows as CasADi expressions; here they become C (CasADi's code
generator), a shared library (the machine's C compiler), and ctypes calls on preallocated NumPy
buffers, about 1 us of Python per call (calling CasADi from Python costs ~120 us: most of the
gain lost). One library per model, cached on disk under a key of the model's content (the
Pinocchio model, the contacts' surfaces, this code's and CasADi's versions), so each model is
compiled once per machine:

    <cache>/<key>/rows.so      the library
    <cache>/<key>/rows.json    the functions' names, sizes and sparsity

A build takes tens of seconds (code generation, then the compiler), so it runs in a separate
process in the background (`CompiledModels.request`): the Python callbacks serve the solves
until it is done, and a solve never waits for a compiler. Without a compiler (or CasADi), the
Python callbacks are all there is, and `status` says why.
"""
import ctypes
import hashlib
import importlib.metadata
import importlib.util
import inspect
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from .constraints import CONE_SMOOTHING   # in the spec: the generated cone rows use it

_log = logging.getLogger(__name__)

# Bump when the generated functions change meaning (the key also hashes symbolic.py and this file).
FORMAT = 2
CACHE_ENV = "CONTACT_PLANNING_COMPILED_CACHE"
COMPILER_ENV = "CC"
# -O0: the compiler takes 3 s for the seed scenario s1's model instead of 15 s (-O1) or 33 s
# (-O2), and the code is at most 2x slower (contact rows and Jacobian 10.5 against 5.4 us, their
# Hessian 17 against 13 us): about 20 us more per Ipopt iteration, 1 % of one. A new model is
# ready in seconds, and setup.sh's step 6 takes a fifth of the time.
COMPILE_FLAGS = ["-O0", "-fPIC", "-shared", "-fno-math-errno"]
MAX_CACHED_MODELS = 64


def default_cache_dir() -> Path:
    explicit = os.environ.get(CACHE_ENV)
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "contact_planning" / "compiled"


def compiler() -> str | None:
    """The C compiler to build with: $CC, else cc/gcc/clang on the PATH; None if there is none."""
    for name in [os.environ.get(COMPILER_ENV), "cc", "gcc", "clang"]:
        if name and shutil.which(name):
            return shutil.which(name)
    return None


# --- what a model's library is built from ------------------------------------------------------
def model_spec(system) -> dict:
    """Everything the generated functions depend on, as JSON-able data plus the model's text.

    Names do not enter the generated code: joints, frames and contacts are renamed by their
    index (`contact_names`), so two Systems that differ only in their names share one library,
    e.g. the sub-systems of two platforms of a row, each translated to its own base
    (core/active.py)."""
    model = pin.Model(system.model)
    model.name = ""
    for joint_id in range(model.njoints):
        model.names[joint_id] = f"joint{joint_id}"
    for frame_id, frame in enumerate(model.frames):
        frame.name = f"frame{frame_id}"
        model.frames[frame_id] = frame
    names = contact_names(system)
    contacts = []
    for contact in system.contacts.values():
        contacts.append({"id": names[contact.id], "mu": contact.mu, "adhesion": contact.adhesion,
                         "a": _surface_spec(contact.a), "b": _surface_spec(contact.b)})
    return {"format": FORMAT, "model": model.saveToString(),
            "free_joints": [e.root_joint_id for e in system.entities.values() if e.root_joint_id],
            "contacts": contacts, "cone_smoothing": CONE_SMOOTHING}


def contact_names(system) -> dict:
    """{contact id: its name in the compiled model}: c0, c1, ... in the System's order."""
    return {contact_id: f"c{index}" for index, contact_id in enumerate(system.contacts)}


def _surface_spec(surface):
    return {"frame_id": int(surface.frame_id), "joint_id": int(surface.joint_id),
            "corners": surface.corners.tolist()}


def spec_key(spec: dict) -> str:
    digest = hashlib.sha256()
    digest.update(json.dumps(spec, sort_keys=True).encode())
    # what writes the functions: symbolic.py and the build below (not the loading code)
    digest.update((Path(__file__).parent / "symbolic.py").read_bytes())
    digest.update(inspect.getsource(build).encode())
    # (the installed version without importing CasADi, which takes ~0.4 s: solves never need it)
    digest.update(importlib.metadata.version("casadi").encode())
    digest.update(" ".join(COMPILE_FLAGS).encode())
    return digest.hexdigest()[:24]


class _Surface:
    def __init__(self, spec):
        self.frame_id, self.joint_id = spec["frame_id"], spec["joint_id"]
        self.corners = np.asarray(spec["corners"], float)


class _Contact:
    def __init__(self, spec):
        self.id, self.mu, self.adhesion = spec["id"], spec["mu"], spec["adhesion"]
        self.a, self.b = _Surface(spec["a"]), _Surface(spec["b"])


class ModelView:
    """What symbolic.SymbolicRows reads of a System, rebuilt from a spec in a build process."""

    def __init__(self, spec):
        self.model = pin.Model()
        self.model.loadFromString(spec["model"])
        self.free_joints = list(spec["free_joints"])
        self.contacts = {c["id"]: _Contact(c) for c in spec["contacts"]}
        self.support_mask = support_masks(self.model)


def support_masks(model) -> np.ndarray:
    """[j, k] True when dof k moves joint j (as System.support_mask)."""
    mask = np.zeros((model.njoints, model.nv), bool)
    for joint_id in range(1, model.njoints):
        for ancestor in model.supports[joint_id]:
            if ancestor:
                joint = model.joints[ancestor]
                mask[joint_id, joint.idx_v:joint.idx_v + joint.nv] = True
    return mask


# --- building: code generation and the compiler ------------------------------------------------
def build(spec: dict, directory: Path, cc: str) -> dict:
    """Generate and compile the model's functions into directory (rows.so, rows.json)."""
    import casadi as ca

    from .symbolic import SymbolicModel, SymbolicRows
    view = ModelView(spec)
    rows = SymbolicRows(view, SymbolicModel(view.model))
    symbolic = rows.symbolic
    symbolic.check(view)
    functions, listing = [], {"contacts": {}}
    options = {"cse": True}   # common subexpressions: ~10 % fewer instructions
    nv = view.model.nv

    inputs, gravity, goal = rows.base()
    functions.append(ca.Function("base_eval", inputs,
                                 [gravity, ca.jacobian(gravity, symbolic.dq), goal,
                                  ca.densify(ca.gradient(goal, symbolic.dq)), rows.placements()],
                                 options))
    mu, sigma = ca.SX.sym("mu", nv), ca.SX.sym("sigma")
    hessian, _ = ca.hessian(ca.dot(mu, gravity) + sigma * goal, symbolic.dq)
    functions.append(ca.Function("base_hess", inputs + [mu, sigma], [ca.tril(hessian)], options))
    listing["base"] = {"free_joints": view.free_joints}
    inputs, bodies = rows.bodies()
    hessian, _ = ca.hessian(bodies, symbolic.dq)
    functions.append(ca.Function("bodies_hess", inputs, [ca.tril(hessian)], options))
    for index, contact in enumerate(view.contacts.values()):
        inputs, contact_rows, torque = rows.contact(contact)
        values = ca.vertcat(contact_rows, torque)
        variables = ca.vertcat(symbolic.dq, inputs[2])
        name = f"contact{index}"
        functions.append(ca.Function(f"{name}_eval", inputs,
                                     [values, ca.jacobian(values, variables)], options))
        lam = ca.SX.sym("lam", values.numel())
        hessian, _ = ca.hessian(ca.dot(lam, values), variables)
        functions.append(ca.Function(f"{name}_hess", inputs + [lam], [ca.tril(hessian)], options))
        listing["contacts"][contact.id] = name
    listing["functions"] = {f.name(): _signature(f) for f in functions}
    listing["nv"], listing["nq"] = nv, view.model.nq

    directory.mkdir(parents=True, exist_ok=True)
    generator = ca.CodeGenerator("rows.c", {"with_header": False, "casadi_int": "long long"})
    for function in functions:
        generator.add(function)
    source = Path(generator.generate(str(directory) + os.sep))
    compiled = subprocess.run([cc, *COMPILE_FLAGS, str(source), "-o", str(directory / "rows.so"),
                               "-lm"], capture_output=True, text=True)
    if compiled.returncode != 0:
        message = (compiled.stderr or compiled.stdout).strip().splitlines()[-3:]
        raise RuntimeError(f"{cc} exited with {compiled.returncode}: " + " | ".join(message))
    (directory / "rows.json").write_text(json.dumps(listing))
    source.unlink()
    return listing


def _signature(function):
    """Sizes of the inputs; nonzero positions (row, col) of each output."""
    outputs = []
    for k in range(function.n_out()):
        sparsity = function.sparsity_out(k)
        rows, cols = sparsity.get_triplet()
        outputs.append({"shape": [sparsity.size1(), sparsity.size2()], "rows": rows, "cols": cols})
    return {"inputs": [function.sparsity_in(k).numel() for k in range(function.n_in())],
            "outputs": outputs}


# --- loading: ctypes calls on NumPy buffers ----------------------------------------------------
class CompiledFunction:
    """One generated function: fill `inputs[k]` (NumPy arrays), call(), read `outputs[k]` (the
    nonzeros of each output, in the order of `sparsity[k]`)."""

    def __init__(self, library, name, signature):
        self._function = getattr(library, name)
        n_arg, n_res, n_iw, n_w = (ctypes.c_longlong() for _ in range(4))
        getattr(library, f"{name}_work")(ctypes.byref(n_arg), ctypes.byref(n_res),
                                         ctypes.byref(n_iw), ctypes.byref(n_w))
        self.inputs = [np.zeros(size) for size in signature["inputs"]]
        self.outputs = [np.zeros(len(o["rows"])) for o in signature["outputs"]]
        self.sparsity = [(np.asarray(o["rows"], int), np.asarray(o["cols"], int), tuple(o["shape"]))
                         for o in signature["outputs"]]
        self._arg = (ctypes.c_void_p * max(n_arg.value, len(self.inputs)))(
            *[a.ctypes.data for a in self.inputs])
        self._res = (ctypes.c_void_p * max(n_res.value, len(self.outputs)))(
            *[r.ctypes.data for r in self.outputs])
        self._iw = (ctypes.c_longlong * max(n_iw.value, 1))()
        self._w = (ctypes.c_double * max(n_w.value, 1))()
        self._function.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        self._function.restype = ctypes.c_int

    def call(self):
        if self._function(self._arg, self._res, self._iw, self._w, 0):
            raise RuntimeError("a compiled function failed")

    def dense(self, k):
        """Output k as a dense array (for tests and checks)."""
        rows, cols, shape = self.sparsity[k]
        out = np.zeros(shape)
        out[rows, cols] = self.outputs[k]
        return out


class CompiledModel:
    """A System's loaded library: its functions by name, the contact functions by contact id."""

    def __init__(self, directory: Path):
        self.directory = directory
        self.listing = json.loads((directory / "rows.json").read_text())
        self._library = ctypes.CDLL(str(directory / "rows.so"))
        self.functions = {name: CompiledFunction(self._library, name, signature)
                          for name, signature in self.listing["functions"].items()}

    def contact(self, contact_id, part):
        return self.functions[f"{self.listing['contacts'][contact_id]}_{part}"]

    def fresh(self):
        """Another instance of the same library (its own buffers: one per concurrent user)."""
        return CompiledModel(self.directory)


# --- the cache and the background builds -------------------------------------------------------
SWITCH_ENV = "CONTACT_PLANNING_DERIVATIVES"   # "python": never compile (A/B runs, checks)
_SHARED = None
_SHARED_LOCK = threading.Lock()


def shared_models() -> "CompiledModels":
    """The process's CompiledModels (one build queue and one set of loaded libraries)."""
    global _SHARED
    with _SHARED_LOCK:
        if _SHARED is None:
            _SHARED = CompiledModels(enabled=os.environ.get(SWITCH_ENV, "compiled") != "python")
        return _SHARED


class CompiledModels:
    """Compiled models by key: loaded from the cache, or built in a background process.

    `request(system)` returns the CompiledModel at once when the cache has it, else starts
    (at most one at a time per process, queued by request order) a build and returns None; a
    later request returns it once the build has finished. `wait(system)` blocks (tests, tools,
    benchmarks)."""

    def __init__(self, cache_dir: Path | None = None, enabled: bool = True):
        self.cache_dir = Path(cache_dir) if cache_dir else default_cache_dir()
        self.enabled = enabled
        self._lock = threading.Lock()
        self._loaded: dict[str, CompiledModel] = {}
        self._builds: dict[str, subprocess.Popen] = {}
        self._failed: dict[str, str] = {}
        self._queue: list[tuple[str, dict]] = []
        self._logs: dict = {}
        self.cc = compiler()
        self.status = self._availability()

    def _availability(self) -> str:
        if not self.enabled:
            return "compiled derivatives switched off: Python callbacks"
        if self.cc is None:
            return ("no C compiler found (set CC, or install gcc): the derivatives are evaluated "
                    "by the Python callbacks, several times slower")
        if importlib.util.find_spec("casadi") is None:
            return "CasADi is not installed: Python callbacks"
        return "ready"

    def request(self, spec: dict, key: str, name: str = "") -> CompiledModel | None:
        """spec and key: model_spec(system) and spec_key(spec), which a caller computes once."""
        if self.status != "ready":
            return None
        with self._lock:
            self._advance()   # reap a finished build first: its outcome decides below
            model = self._loaded.get(key) or self._load(key)
            if model is not None or key in self._failed:
                return model
            if key not in self._builds and all(k != key for k, _ in self._queue):
                self._queue.append((key, spec))
                _log.info("compiling the derivatives of model %s in the background (key %s); "
                          "Python callbacks meanwhile", name, key)
                self._advance()
        return None

    def wait(self, spec: dict, key: str, timeout: float = 900.0) -> CompiledModel | None:
        """Block until the model is compiled (None if the build failed: see failure(key))."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            model = self.request(spec, key)
            if model is not None or self.status != "ready" or key in self._failed:
                return model
            time.sleep(0.05)
        return None

    def failure(self, key: str) -> str | None:
        return self._failed.get(key)

    def _load(self, key):
        directory = self.cache_dir / key
        if not (directory / "rows.json").is_file():
            return None
        try:
            model = CompiledModel(directory)
        except (OSError, ValueError, KeyError, AttributeError) as exc:
            _log.warning("compiled model %s unreadable (%s): rebuilding it", directory, exc)
            shutil.rmtree(directory, ignore_errors=True)
            return None
        self._loaded[key] = model
        os.utime(directory)   # most recently used, for the cache's eviction
        return model

    def _log_file(self, key):
        """The build's error output: a file, which a long compiler message cannot fill up."""
        self._logs[key] = open(self.cache_dir / f"{key}.log", "w")
        return self._logs[key]

    def _advance(self):
        """Reap a finished build, start the next queued one."""
        for key, process in list(self._builds.items()):
            code = process.poll()
            if code is None:
                continue
            del self._builds[key]
            self._logs.pop(key).close()
            log = self.cache_dir / f"{key}.log"
            if code != 0 and not (self.cache_dir / key / "rows.json").is_file():
                error = log.read_text(errors="replace").strip() if log.is_file() else ""
                self._failed[key] = error.splitlines()[-1] if error else f"exit {code}"
                _log.warning("compiling model %s failed: %s (%s)", key, self._failed[key], log)
            else:
                log.unlink(missing_ok=True)
        if self._builds or not self._queue:
            return
        key, spec = self._queue.pop(0)
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        spec_file = tempfile.NamedTemporaryFile("w", suffix=".json", dir=self.cache_dir,
                                                delete=False)
        with spec_file:
            json.dump(spec, spec_file)
        # at a lower priority than the solves (`nice`: a preexec_fn is unsafe in a process with
        # threads, as a ROS node is)
        nice = [shutil.which("nice"), "-n", "5"] if shutil.which("nice") else []
        self._builds[key] = subprocess.Popen(
            nice + [sys.executable, "-m", "posture_generator.core.build_models", "build",
                    spec_file.name, str(self.cache_dir / key), self.cc],
            stdout=subprocess.DEVNULL, stderr=self._log_file(key), text=True,
            env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})


def build_into_cache(spec_path: str, target: str, cc: str) -> int:
    """The build process: one model into target, atomically (a half-built one never shows)."""
    target = Path(target)
    spec = json.loads(Path(spec_path).read_text())
    os.unlink(spec_path)
    lock_path = target.parent / f"{target.name}.lock"
    import fcntl
    with open(lock_path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)   # another process building the same model: wait
        if (target / "rows.json").is_file():
            return 0
        work = Path(tempfile.mkdtemp(prefix=f"{target.name}.", dir=target.parent))
        try:
            started = time.perf_counter()
            build(spec, work, cc)
            os.rename(work, target)
            print(f"compiled {target} in {time.perf_counter() - started:.1f} s")
        finally:
            shutil.rmtree(work, ignore_errors=True)
    _evict(target.parent)
    return 0


def _evict(cache_dir: Path):
    """Keep the MAX_CACHED_MODELS most recently used models."""
    entries = sorted((p for p in cache_dir.iterdir() if (p / "rows.json").is_file()),
                     key=lambda p: p.stat().st_mtime, reverse=True)
    for old in entries[MAX_CACHED_MODELS:]:
        shutil.rmtree(old, ignore_errors=True)


def precompile(config_dir: str) -> int:
    """Build the models of every scenario in <config_dir>/scenarios into the cache (setup.sh)."""
    from .library import ModelLibrary
    from .system import System
    config = Path(config_dir)
    library = ModelLibrary([config], [config / "scenarios"])
    models = CompiledModels()
    if models.status != "ready":
        print(f"not compiled: {models.status}")
        return 0
    started, built, failed = time.perf_counter(), 0, []
    for name in library.scenario_names():
        spec = model_spec(System(library.load_scenario(name), library))
        key = spec_key(spec)
        if models.request(spec, key) is not None:
            continue
        built += 1
        if models.wait(spec, key) is None:
            failed.append(f"{name}: {models.failure(key)}")
    for line in failed:
        print(line, file=sys.stderr)
    print(f"{len(library.scenario_names())} scenarios' models in {models.cache_dir} "
          f"({built} compiled in {time.perf_counter() - started:.0f} s"
          + (f", {len(failed)} failed" if failed else "") + ")")
    return 1 if failed else 0
