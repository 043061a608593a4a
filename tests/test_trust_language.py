"""Issue 18, items 12 and 13: a parsed specification prints with the names and seconds it was
written in, messages show plain numbers, and a signal must have the declared channels."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import examples
from helpers import formulas
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from stljax.errors import SignalError
from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_fn
from stljax.kernels.robustness import robustness_trace
from stljax.language.formula import Always
from stljax.language.formula import Predicate
from stljax.language.formula import SpecContext
from stljax.language.formula import always
from stljax.language.formula import nnf
from stljax.language.formula import spec_context
from stljax.language.parser import parse
from stljax.language.printing import to_string
from stljax.language.regions import Polytope
from stljax.smooth.robustness import smooth_robustness
from stljax.smooth.robustness import smooth_robustness_fn
from stljax.smooth.robustness import smooth_robustness_trace

GOAL = Polytope.from_box([0.5, 0.5], [0.9, 0.9], name="goal")


# ---------------------------------------------------------------------------------------------
# Item 12: names and seconds


def test_str_of_a_parsed_spec_shows_the_signal_names_not_channel_indices():
    spec = parse("G[0,10](x - y <= 1) & F[2,5] (x, y) in goal", signals=["x", "y"],
                 regions={"goal": GOAL})
    text = str(spec)
    assert "s[" not in text
    assert text.startswith("(G[0,10](x - y <= 1.0) & F[2,5]((x <= 0.9 & y <= 0.9 & ")


def test_str_of_a_spec_written_in_seconds_shows_seconds_not_steps():
    spec = parse("F[5,8](x >= 1) & G[0,0.3](x <= 2)", signals=["x"], dt=0.1)
    assert spec.operands[0] == parse("F[50,80](x >= 1)", signals=["x"])  # steps inside
    assert str(spec) == "(F[5,8](x >= 1.0) & G[0,0.3](x <= 2.0))"
    assert parse(str(spec), signals=["x"], dt=0.1) == spec


def test_explicit_to_string_arguments_override_the_context():
    spec = parse("F[5,8](x >= 1)", signals=["x"], dt=0.1)
    assert to_string(spec, ["speed"]) == "F[5,8](speed >= 1.0)"
    assert to_string(spec, dt=1) == "F[50,80](x >= 1.0)"
    assert to_string(spec, dt=0.05) == "F[2.5,4](x >= 1.0)"


def test_context_is_ignored_by_equality_hash_and_repr():
    named = parse("G[0,2](x >= 1)", signals=["x"], dt=0.5)
    plain = Always(Predicate((0,), (1.0,), 1.0), 0, 4)
    assert named == plain and hash(named) == hash(plain)
    assert "context" not in repr(named)
    assert spec_context(named) == SpecContext(("x",), 0.5)
    assert spec_context(plain) is None


@pytest.mark.parametrize(
    "text",
    ["!(x >= 1) & F[0.5,1](!(x - y <= 2))", "(x >= 0) U[0,1] !(y >= 1)", "x >= 1 -> y >= 2",
     "!((x, y) in goal)"],
)
def test_context_survives_negation_normal_form(text):
    spec = parse(text, signals=["x", "y"], regions={"goal": GOAL}, dt=0.5)
    context = SpecContext(("x", "y"), 0.5)
    assert spec_context(nnf(spec)) == context
    assert "s[" not in str(nnf(spec))
    assert parse(str(nnf(spec)), signals=["x", "y"], dt=0.5) == nnf(spec)
    # the builders keep it too
    assert spec_context(always(spec, 0, 2) & ~spec) == context


def test_mixed_contexts_print_channel_indices():
    a = parse("x >= 1", signals=["x"])
    b = parse("u >= 1", signals=["u"])
    assert spec_context(a & b) is None
    assert str(a & b) == "(s[0] >= 1.0 & s[0] >= 1.0)"
    # a predicate built by hand does not hide the context of the parsed ones
    assert str(a & Predicate((0,), (2.0,), 0.0)) == "(x >= 1.0 & 2.0*x >= 0.0)"


def test_mapping_with_a_gap_prints_the_unnamed_channel_as_an_index():
    spec = parse("x + s[1] - z >= 0", signals={"x": 0, "z": 2})
    assert str(spec) == "x + s[1] - z >= 0.0"
    assert parse(str(spec), signals={"x": 0, "z": 2}) == spec


@settings(max_examples=examples(100), deadline=None)
@given(formulas(n_channels=3), st.sampled_from([0.1, 0.2, 0.25, 1e-3, 3.0]))
def test_parsed_random_formulas_print_back_in_seconds(phi, dt):
    names = ["x", "y", "z"]
    spec = parse(to_string(phi, names, dt=dt), signals=names, dt=dt)
    assert spec == phi
    assert parse(str(spec), signals=names, dt=dt) == spec
    assert parse(str(nnf(spec)), signals=names, dt=dt) == nnf(spec)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: parse("x >= 0", signals=["x"], dt=np.float64(-0.2)),
         r"dt must be a finite number > 0, got -0\.2$"),
        (lambda: parse("x >= c", signals=["x"], constants={"c": np.float64(np.inf)}),
         r"constant 'c' must be finite, got inf$"),
        (lambda: Always(Predicate((0,), (1.0,), 0.0), np.float64(1.5), 3),
         r"interval start must be an integer number of steps, got 1\.5$"),
        (lambda: GOAL.shrink(np.float64(np.nan)), r"margin must be finite, got nan$"),
    ],
)
def test_messages_show_plain_numbers_not_numpy_reprs(call, match):
    with pytest.raises((ValueError, TypeError)) as info:
        call()
    assert "np." not in str(info.value)
    assert info.match(match)


# ---------------------------------------------------------------------------------------------
# Item 13: one channel rule for the API and the command line

SPEC = "G(x >= 0 & y <= 1)"


def _entry_points():
    return {
        "robustness": lambda f, s: robustness(f, s, engine="jax"),
        "robustness_native": lambda f, s: robustness(f, s, engine="native"),
        "robustness_trace": lambda f, s: robustness_trace(f, s, engine="jax"),
        "robustness_fn": lambda f, s: robustness_fn(f)(s),
        "smooth_robustness": lambda f, s: smooth_robustness(f, s, beta=10.0),
        "smooth_robustness_trace": lambda f, s: smooth_robustness_trace(f, s, beta=10.0),
        "smooth_robustness_fn": lambda f, s: smooth_robustness_fn(f)(s, 10.0),
    }


@pytest.mark.parametrize("entry", sorted(_entry_points()))
@pytest.mark.parametrize("n", [1, 3])
def test_signal_with_other_than_the_declared_channels_is_rejected(entry, n):
    spec = parse(SPEC, signals=["x", "y"])
    signal = np.ones((4, n), np.float32)
    with pytest.raises(SignalError, match=(
            rf"signal has {n} channels but the formula was parsed with 2 declared signals "
            rf"\(x, y\)")):
        _entry_points()[entry](spec, signal)
    _entry_points()[entry](spec, np.ones((4, 2), np.float32))  # exactly 2: fine


@pytest.mark.parametrize("entry", sorted(_entry_points()))
def test_formula_without_declared_signals_needs_at_least_the_channels_it_reads(entry):
    for spec in (parse("G(s[0] >= 0 & s[1] <= 1)"), parse("G(s[0] >= 0 & s[1] <= 1)", dt=0.1)):
        _entry_points()[entry](spec, np.ones((4, 3), np.float32))
        with pytest.raises(SignalError, match="it needs 2 channels, but the signal has 1"):
            _entry_points()[entry](spec, np.ones((4, 1), np.float32))


def test_formula_reading_beyond_the_declared_signals_says_so():
    spec = parse("s[2] >= 0", signals=["x", "y"])
    with pytest.raises(SignalError, match=r"reads channel 2, beyond the 2 declared signals"):
        robustness(spec, np.ones((4, 3)))


def test_verify_api_applies_the_declared_channel_rule():
    """verify() accepted a 3-channel signal for a spec parsed with 2 declared signals."""
    import numpy as np

    from stljax import parse
    from stljax.verification.pipeline import verify

    spec = parse("G(x >= 0)", signals=["x", "y"])
    result = verify(spec, np.ones((2, 5, 3), np.float32))
    assert (result.invalid != 0).all()
    assert (verify(spec, np.ones((2, 5, 2), np.float32)).invalid == 0).all()
    with pytest.raises(ValueError, match="parsed with 2 declared signals"):
        verify(spec, np.ones((2, 5, 3), np.float32), n_channels=3)


def test_mpc_window_message_for_a_spec_in_seconds_says_seconds():
    """The MPC's 'window starts after the run' message mixed seconds (the spec) and steps."""
    from planners.mpc.spec import MpcSpecError
    from planners.mpc.spec import split_spec
    from stljax import parse

    spec = parse("F[15,16](x >= 1)", signals=["x", "y"], dt=0.1)
    with pytest.raises(MpcSpecError, match=r"starts at 15 s \(step 150\), after the end of the "
                       r"run at 10 s \(step 100\)"):
        split_spec(spec, max_steps=100, horizon=20)


def test_smooth_float64_input_is_computed_in_float64():
    """smooth_robustness computed float64 signals in float32 with x64 off (0.5 for 0.3)."""
    import jax

    from stljax import parse
    from stljax.smooth.robustness import smooth_robustness
    from stljax.smooth.robustness import smooth_robustness_trace

    spec = parse("G(x >= 5000000)", signals=["x"])
    signal = np.full((1, 10, 1), 5000000.3)
    value = smooth_robustness(spec, signal, beta=1e6)
    assert value.dtype == np.float64
    assert abs(float(value[0]) - (0.3 - np.log(10) / 1e6)) < 1e-9
    assert smooth_robustness_trace(spec, signal, beta=1e6).dtype == np.float64
    assert smooth_robustness(spec, signal, beta=1e6, dtype="float32").dtype == np.float32
    assert not jax.config.read("jax_enable_x64")
