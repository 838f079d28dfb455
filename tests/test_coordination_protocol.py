"""The CoordinationLaw protocol (autopilot.coordination): the five laws declare it, are
instances of it at run time, and their methods have its signatures exactly."""
import inspect
import math

import pytest

from autopilot.coordination import (CoordinationLaw, CoordMemory, DecentralizedPF,
                                    DecentralizedPT, FRPFormationPT, IndividualFormationPT,
                                    LeaderFollowerPF, Neighbour, OwnState)
from autopilot.paths import StraightLine

LINE = StraightLine()
LAWS = {
    "LeaderFollowerPF": LeaderFollowerPF(leader=1, vehicle=2, baseline=LINE),
    "DecentralizedPF": DecentralizedPF(LINE),
    "FRPFormationPT": FRPFormationPT(),
    "IndividualFormationPT": IndividualFormationPT(k_tau_eff=0.5),
    "DecentralizedPT": DecentralizedPT(k_tau_eff=0.5),
}
METHODS = ("init_memory", "reference_rate", "step", "value", "aux")


def test_the_protocol_has_the_five_methods():
    names = sorted(n for n in vars(CoordinationLaw) if not n.startswith("_"))
    assert names == sorted(METHODS)


@pytest.mark.parametrize("name", sorted(LAWS))
def test_each_law_is_a_coordination_law(name):
    law = LAWS[name]
    assert type(law).__name__ == name
    assert isinstance(law, CoordinationLaw)
    assert CoordinationLaw in type(law).__mro__          # declared, not only structural


@pytest.mark.parametrize("name", sorted(LAWS))
@pytest.mark.parametrize("method", METHODS)
def test_each_method_signature_matches_the_protocol(name, method):
    want = inspect.signature(getattr(CoordinationLaw, method))
    got = inspect.signature(getattr(type(LAWS[name]), method))
    assert str(got) == str(want)
    assert [(p.name, p.kind, p.default) for p in got.parameters.values()] == \
        [(p.name, p.kind, p.default) for p in want.parameters.values()]
    # every law implements it (nothing is inherited from the protocol's stubs)
    assert getattr(type(LAWS[name]), method) is not getattr(CoordinationLaw, method)


def test_an_object_lacking_a_method_is_not_a_coordination_law():
    class Partial:
        def init_memory(self, t, tau0=0.0):
            return CoordMemory(tau0)

        def reference_rate(self, tau):
            return 1.0

    assert not isinstance(Partial(), CoordinationLaw)


def test_driving_the_five_laws_through_the_protocol():
    # one period each, silence: the value broadcast and the memory after dt = 0.5 s
    got = {}
    for name, law in LAWS.items():
        mem = law.init_memory(0.0, tau0=2.0)
        out, mem2 = law.step(0.0, 0.5, OwnState(tau=2.0, tau_dot=0.25), {}, LINE, mem)
        got[name] = (law.value(2.0, mem2), mem2.tau0, law.reference_rate(2.0))
    assert got == {
        "LeaderFollowerPF": (2.0, 2.0, 1.0),
        "DecentralizedPF": (2.0, 2.0, 1.0),
        "FRPFormationPT": (2.5, 2.5, 1.0),
        "IndividualFormationPT": (2.0, 2.5, 1.0),
        "DecentralizedPT": (2.0, 2.5, 1.0),
    }
    nb = {1: Neighbour(3.0, 0.5)}
    out, _ = LAWS["DecentralizedPT"].step(0.0, 0.5, OwnState(tau=2.0), nb, LINE,
                                          CoordMemory(2.0))
    assert out.injected == -1.0 and math.isclose(out.ref.tau_d, 4.0)
