"""Fixtures shared by the test files.

``plant`` is the nominal design model, built once per session: building it loads the compiled
equations of motion and solves the pre-crash equilibrium, and no test changes it (a test that needs
other parameters builds its own ``DesignModel``). ``best_passive(spec)`` is the best passive belt
on ``plant`` for a pulse spec (a sweep of load-limiter levels), run once per spec and session.
``one_design`` is the firmware's one design (``make_design(None)`` on ``plant``, up to a minute when
not cached), read once per session; ``per_pulse_design(spec)`` the clairvoyant design for a pulse spec
(the CTI search on top), once per spec and session. Do not change the dicts they return.

``design_dict``, ``design`` and ``rig`` are the firmware-core tests' synthetic design
(tests/rt_rig.py): the 3-mass chain as a dict and loaded, and a fresh activated ``Rig`` per test.

``terminal_sigint``: the children a test starts meet SIGINT as a terminal's foreground job does (its
default action), whatever the suite itself was started with: a shell's background job (``make test
&`` in a script) runs with SIGINT ignored, a disposition every child would inherit, and a Python
started with SIGINT ignored never raises KeyboardInterrupt.

Each fixture imports what it needs when it runs, so that a broken module fails the tests that use
it, not the collection of the whole suite.

Under pytest-xdist every worker is its own process with its own session. The designs are shared
across workers (and runs) by the design cache (``sim.design.cache``: keyed by every input and the
code), so a second worker reads what the first made. Other expensive results (``best_passive(spec)``)
are made once per RUN through :func:`shared`: the same load-or-make-under-a-lock of
``sim.design.cache.cached``, with a pickle in the run's common temporary folder (new for each run, so
nothing from an earlier checkout is ever read).
"""

from __future__ import annotations

import hashlib
import pickle

import pytest


@pytest.fixture(scope="session")
def shared(tmp_path_factory):
    """``shared(name, compute)``: ``compute()`` made once per test run across xdist workers."""
    from sim.design.cache import cached

    root = tmp_path_factory.getbasetemp()
    if root.name.startswith("popen-gw"):  # an xdist worker's folder: share its parent
        root = root.parent
    folder = root / "shared-results"
    mem: dict = {}

    def get(name: str, compute):
        if name not in mem:
            path = folder / (hashlib.sha256(name.encode()).hexdigest()[:32] + ".pickle")
            mem[name] = cached(path, compute, pickle.dumps, pickle.loads)
        return mem[name]

    return get


@pytest.fixture(scope="session")
def plant():
    """The nominal ``sim.model.plant.DesignModel()``."""
    from sim.model.plant import DesignModel

    return DesignModel()


@pytest.fixture(scope="session")
def best_passive(plant, shared):
    """``best_passive(spec)``: ``sim.crash.baselines.best_passive_belt(parse_pulse(spec), plant)`` with the
    default S0, i.e. (level in N, its trace, its injury summary); the results are shared, do not change
    them."""
    from sim.crash.baselines import best_passive_belt
    from sim.crash.pulses import parse_pulse

    def get(spec: str):
        return shared(f"best_passive {spec}", lambda: best_passive_belt(parse_pulse(spec), plant))

    return get


@pytest.fixture(scope="session")
def one_design(plant):
    """``sim.design.design_file.make_design(None, plant=plant)``: the firmware's one design."""
    from sim.design.design_file import make_design

    return make_design(None, plant=plant)


@pytest.fixture(scope="session")
def per_pulse_design(plant):
    """``per_pulse_design(spec)``: ``make_design(parse_pulse(spec), plant=plant)``, the clairvoyant
    design with the default settings (electric, CTI objective), made once per spec (the design
    cache) and read once per session."""
    from sim.crash.pulses import parse_pulse
    from sim.design.design_file import make_design

    cache: dict = {}

    def get(spec: str) -> dict:
        if spec not in cache:
            cache[spec] = make_design(parse_pulse(spec), plant=plant)
        return cache[spec]

    return get


@pytest.fixture(scope="module")
def design_dict():
    """The synthetic 3-mass chain design (6 states) as a dict with its hash."""
    from rt_rig import make_design

    return make_design(3)


@pytest.fixture(scope="module")
def design(design_dict):
    """``design_dict`` loaded by ``rt.config.load_design``."""
    from rt.config import load_design

    return load_design(design_dict)


@pytest.fixture
def rig(design):
    """A ``Rig`` on ``design``, activated at tick 0 (STANDBY from the first step)."""
    from rt_rig import Rig

    r = Rig(design)
    r.core.activate(0)
    return r


@pytest.fixture
def terminal_sigint():
    """SIGINT at Python's default handler while the test runs (restored after): a child exec'd now
    starts with SIGINT at its default action, not an ignored SIGINT inherited from the suite."""
    import signal

    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)
