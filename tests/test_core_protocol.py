"""Both firmware cores satisfy ``rt.core_view.CoreView``, and the Protocol lists every member they share.

``sim.codegen.c_firmware.CCore`` mirrors ``rt.core.Core`` by hand. The Protocol is the list of what
the mirror must keep: a public member added to one core and not the other, or to both and not to the
Protocol, fails here (unless it is named below as one core's own on purpose).
"""

from __future__ import annotations

import inspect
import types

import pytest
from designs import make_design

from rt.core import Core
from rt.core_view import CoreView, ReferenceView
from sim.common import cbuild

#: public members one core has on purpose and the other has not
CORE_ONLY = {"codec"}  # a caller's codec (the C core has its own generated one)
CCORE_ONLY = {"implementation", "mac", "limited"}  # its name, the C's HMAC for tests, a C output


needs_cc = pytest.mark.skipif(not cbuild.have_compiler(), reason="no C compiler")


def protocol_members(proto: type) -> set[str]:
    """The public names a Protocol class declares (methods, properties, annotated attributes)."""
    names = {n for n in vars(proto) if not n.startswith("_")}
    return names | {n for n in getattr(proto, "__annotations__", {}) if not n.startswith("_")}


def public(obj: object) -> set[str]:
    return {n for n in dir(obj) if not n.startswith("_")}


@pytest.fixture(scope="module")
def cores():
    from sim.codegen.c_firmware import CCore

    design = make_design(3, "online")
    py, c = Core(), CCore()
    py.configure(design)
    c.configure(design)
    return py, c


@needs_cc
def test_both_cores_satisfy_the_protocol(cores):
    for core in cores:
        assert isinstance(core, CoreView), type(core).__name__
        assert isinstance(core.reference, ReferenceView), type(core).__name__


@needs_cc
def test_the_protocol_lists_every_member_the_cores_share(cores):
    py, c = (public(core) for core in cores)
    members = protocol_members(CoreView)
    assert members == py & c
    assert py - members == CORE_ONLY
    assert c - members == CCORE_ONLY


@needs_cc
def test_the_methods_take_the_same_parameters(cores):
    """Same parameter names, kinds and defaults-or-not in both cores and the Protocol."""
    def shape(fn) -> list[tuple[str, object, bool]]:
        return [(p.name, p.kind, p.default is inspect.Parameter.empty)
                for p in inspect.signature(fn).parameters.values()]

    methods = [n for n in protocol_members(CoreView) if inspect.isfunction(vars(CoreView)[n])]
    assert {"configure", "step", "activate", "trigger"} <= set(methods)
    for name in methods:
        want = shape(vars(CoreView)[name])
        for core in cores:
            assert shape(getattr(type(core), name)) == want, (type(core).__name__, name)


def test_a_core_without_one_view_does_not_satisfy_it():
    """The isinstance check bites: every member present passes, one missing fails."""
    members = protocol_members(CoreView)
    assert isinstance(types.SimpleNamespace(**dict.fromkeys(members, 0)), CoreView)
    assert not isinstance(types.SimpleNamespace(**dict.fromkeys(members - {"x_hat"}, 0)), CoreView)
