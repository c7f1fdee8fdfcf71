"""The C kernels of `ppo` (algorithms/ppo/_kernels.c) against its Python and NumPy code."""

from __future__ import annotations

import numpy as np
import pytest

from mcabench.algorithms.ppo import kernels
from mcabench.algorithms.ppo.cueing import PPOConfig, PPOCueing
from mcabench.algorithms.ppo.guard import SwayGuard
from mcabench.algorithms.ppo.policy import LONGITUDINAL_POLICY
from mcabench.algorithms.ppo.variants import PPOPreviewCueing
from mcabench.registry import scenario_generator
from mcabench.runner import make_setup, simulate

TanhActor = kernels.TanhActor
sway_can_stop = kernels.sway_can_stop
needs_kernels = pytest.mark.skipif(TanhActor is None, reason="the C extension was not built")


def test_the_extension_is_built_here() -> None:
    """The extension is optional for users without a compiler, but this project's install
    (the quick start, CI) has one, and a kernel silently missing would move every `ppo`
    timing: here its absence fails (the tests below are skipped then)."""
    assert TanhActor is not None, "reinstall with `pip install -e .` (gcc and Python headers)"
    assert sway_can_stop is not None and kernels.sway_largest_safe is not None


def numpy_actor(x: np.ndarray, w0: np.ndarray, w1: np.ndarray, w2: np.ndarray) -> np.ndarray:
    return np.tanh(np.tanh(x @ w0) @ w1) @ w2


def random_actor(rng: np.random.Generator, n_in: int, h1: int = 64, h2: int = 64):
    w0 = rng.normal(scale=1.0 / np.sqrt(n_in), size=(n_in, h1))
    w1 = rng.normal(scale=1.0 / np.sqrt(h1), size=(h1, h2))
    w2 = rng.normal(scale=1.0 / np.sqrt(h2), size=(h2, 2))
    return w0, w1, w2


@needs_kernels
@pytest.mark.parametrize(("n_head", "n_tail"), [(8, 0), (8, 24), (8, 32), (3, 5)])
def test_mean_equals_the_numpy_actor(n_head: int, n_tail: int) -> None:
    rng = np.random.default_rng(n_head * 100 + n_tail)
    w0, w1, w2 = random_actor(rng, n_head + n_tail, 48, 40)
    actor = TanhActor(w0, w1, w2)
    assert actor.n_in == n_head + n_tail
    src = rng.normal(scale=3.0, size=50)
    for _ in range(200):
        head = rng.normal(scale=3.0, size=n_head)
        idx = rng.integers(0, len(src), size=n_tail)
        got = actor.mean(tuple(head.tolist()), src if n_tail else None, idx if n_tail else None)
        want = numpy_actor(np.concatenate((head, src[idx])), w0, w1, w2)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)


@needs_kernels
def test_the_error_filter_is_numpys_and_follows_the_head() -> None:
    """``err_a``, ``err_b``: the actor's own filter ``x <- A x + B e`` (the vestibular error
    state), stepped as NumPy's ``A.dot(x) + B.dot(e)``; its states enter after the head."""
    from mcabench.algorithms.ppo.config import MDPConfig
    from mcabench.algorithms.ppo.mdp import vestibular_model

    ss = vestibular_model(MDPConfig(error_state=True))
    rng = np.random.default_rng(6)
    w0, w1, w2 = random_actor(rng, 8 + 4 + 6)
    actor = TanhActor(w0, w1, w2, err_a=np.array(ss.A), err_b=np.array(ss.B))
    x = np.zeros(4)
    src = rng.normal(size=20)
    idx = np.arange(6, dtype=np.int64)
    for _ in range(500):
        e = rng.normal(scale=(0.5, 0.05))
        actor.error_step(float(e[0]), float(e[1]))
        x = ss.A.dot(x) + ss.B.dot(e)
        np.testing.assert_allclose(actor.error_state, x, rtol=1e-14, atol=1e-300)
        head = rng.normal(size=8)
        want = numpy_actor(np.concatenate((head, x, src[idx])), w0, w1, w2)
        np.testing.assert_allclose(
            actor.mean(tuple(head.tolist()), src, idx), want, rtol=0, atol=1e-13
        )
    assert np.max(np.abs(x)) > 1e-3  # a state that matters
    actor.error_reset()
    assert actor.error_state == (0.0,) * 4
    with pytest.raises(ValueError, match="both err_a and err_b"):
        TanhActor(w0, w1, w2, err_a=np.array(ss.A))
    with pytest.raises(ValueError, match="square"):
        TanhActor(w0, w1, w2, err_a=np.zeros((4, 3)), err_b=np.zeros((4, 2)))
    with pytest.raises(ValueError, match="err_b has shape"):
        TanhActor(w0, w1, w2, err_a=np.array(ss.A), err_b=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="no error filter"):
        TanhActor(w0, w1, w2).error_step(0.0, 0.0)
    with pytest.raises(ValueError, match="error filter 4"):
        actor.mean(tuple(range(15)), None, None)


@needs_kernels
def test_tail_from_a_strided_two_column_array() -> None:
    """A held preview is a broadcast (stride 0) view: gathered by its strides, not copied."""
    rng = np.random.default_rng(3)
    w0, w1, w2 = random_actor(rng, 8 + 6)
    actor = TanhActor(w0, w1, w2)
    held = np.broadcast_to(np.array([1.5, -0.02]), (120, 2))
    columns = np.asfortranarray(rng.normal(size=(120, 2)))
    flat = np.array([0, 1, 19, 38, 239, 238], dtype=np.int64)
    head = tuple(rng.normal(size=8).tolist())
    for src in (held, columns, rng.normal(size=(120, 2))[::-1]):
        want = numpy_actor(np.concatenate((head, np.ravel(src)[flat])), w0, w1, w2)
        np.testing.assert_allclose(actor.mean(head, src, flat), want, rtol=0, atol=1e-13)


@needs_kernels
def test_saturated_and_zero_inputs() -> None:
    rng = np.random.default_rng(4)
    w0, w1, w2 = random_actor(rng, 8)
    actor = TanhActor(w0, w1, w2)
    assert actor.mean((0.0,) * 8, None, None) == (0.0, 0.0)  # odd: zero state, zero action
    for scale in (1e3, 1e300):
        head = rng.normal(scale=scale, size=8)
        want = numpy_actor(head, w0, w1, w2)
        np.testing.assert_allclose(actor.mean(tuple(head.tolist()), None, None), want, atol=1e-13)
    odd = actor.mean(tuple((-head).tolist()), None, None)
    np.testing.assert_array_equal(odd, -np.asarray(actor.mean(tuple(head.tolist()), None, None)))


@needs_kernels
def test_bad_arguments_are_refused() -> None:
    rng = np.random.default_rng(5)
    w0, w1, w2 = random_actor(rng, 10)
    with pytest.raises(ValueError, match="w1 has shape"):
        TanhActor(w0, w1[:5], w2)
    with pytest.raises(ValueError, match="2-D float64"):
        TanhActor(w0.astype(np.float32), w1, w2)
    with pytest.raises(ValueError, match=r"expected \(64, 2\)"):
        TanhActor(w0, w1, np.zeros((64, 3)))
    with pytest.raises(ValueError, match="not C-contiguous"):
        TanhActor(np.asfortranarray(w0), w1, w2)
    actor = TanhActor(w0, w1, w2)
    src, idx = np.zeros(4), np.array([0, 1], dtype=np.int64)
    head = (0.0,) * 8
    with pytest.raises(IndexError, match=r"idx\[1\] = 4"):
        actor.mean(head, src, np.array([0, 4], dtype=np.int64))
    with pytest.raises(IndexError, match=r"idx\[0\] = -1"):
        actor.mean(head, src, np.array([-1, 0], dtype=np.int64))
    with pytest.raises(ValueError, match="1-D int64"):
        actor.mean(head, src, idx.astype(np.int32))
    with pytest.raises(ValueError, match="idx has 1 entries"):
        actor.mean(head, src, idx[:1])
    with pytest.raises(ValueError, match="give src and idx"):
        actor.mean(head, None, None)
    with pytest.raises(ValueError, match="head has 11 values"):
        actor.mean((0.0,) * 11, None, None)
    with pytest.raises(TypeError, match="tuple"):
        actor.mean([0.0] * 8, src, idx)
    with pytest.raises(TypeError):
        actor.mean(("x",) * 8, src, idx)


def run_both(make, scenario_id: str, preview: str = "oracle"):
    scenario = scenario_generator(scenario_id).generate(seed=0, dt=0.012)
    out = {}
    for kernel in ("numpy", "c"):
        alg = make(kernel)
        assert alg.describe()["actor_kernel_used"] == kernel
        traj = simulate(alg, scenario, make_setup(alg, scenario, preview=preview))
        out[kernel] = traj.to_pandas().drop(columns="latency_ns").to_numpy()
    return out


@needs_kernels
@pytest.mark.parametrize("scenario_id", ["iso3888-1-dlc", "iso3888-2-lc"])
def test_ppo_runs_the_same_on_both_kernels(scenario_id: str) -> None:
    """`ppo` (a history, the guard acting on ISO 3888-2) gives the same run on either kernel."""
    out = run_both(
        lambda k: PPOCueing(
            PPOConfig(guard=True, longitudinal_policy=LONGITUDINAL_POLICY.name, actor_kernel=k)
        ),
        scenario_id,
    )
    np.testing.assert_allclose(out["c"], out["numpy"], rtol=0, atol=1e-9)


@needs_kernels
@pytest.mark.parametrize("preview", ["oracle", "hold"])
def test_ppo_preview_runs_the_same_on_both_kernels(preview: str) -> None:
    policy = PPOPreviewCueing().config.policy
    out = run_both(
        lambda k: PPOPreviewCueing(PPOConfig(policy=policy, actor_kernel=k)), "iso3888-1-dlc",
        preview,
    )  # fmt: skip
    np.testing.assert_allclose(out["c"], out["numpy"], rtol=0, atol=1e-9)


@needs_kernels
def test_actor_kernel_setting() -> None:
    with pytest.raises(ValueError, match="actor_kernel must be auto, c or numpy"):
        PPOConfig(actor_kernel="fortran")  # type: ignore[arg-type]
    assert PPOCueing().describe()["actor_kernel_used"] == "c"
    assert PPOCueing().describe()["actor_kernel"] == "auto"


@needs_kernels
def test_actor_kernel_c_without_the_extension(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(kernels, "TanhActor", None)
    with pytest.raises(ValueError, match="was not built"):
        PPOConfig(actor_kernel="c")
    assert PPOCueing().describe()["actor_kernel_used"] == "numpy"  # auto falls back


def random_states(rng: np.random.Generator, n: int, y_span: float) -> list[list[float]]:
    """``n`` random ``(y, v, a, da)`` of a platform with the MDP's action scale 0.1."""
    return np.column_stack((
        rng.uniform(-y_span, y_span, n), rng.uniform(-1.5, 1.5, n),
        rng.uniform(-5.0, 5.0, n), rng.uniform(-0.1, 0.1, n),
    )).tolist()  # fmt: skip


def python_can_stop(guard: SwayGuard, y: float, v: float, a: float, da: float) -> bool:
    """SwayGuard.filter's own test, as its Python lines run it."""
    y1, v1, a1 = guard._after(y, v, a, da)
    if (guard.peak(y1, v1, a1) if v1 > 0.0 or a1 > 0.0 else y1) > guard.y_limit:
        return False
    return not ((guard.peak(-y1, -v1, -a1) if v1 < 0.0 or a1 < 0.0 else -y1) > guard.y_limit)


@needs_kernels
def test_sway_can_stop_decides_as_the_python_guard() -> None:
    """Random states, and states on the edge (the guard's own answers and one grid step
    beyond them), where a last-bit difference would flip the decision."""
    rng = np.random.default_rng(6)
    guard = SwayGuard(1.19, 0.1, 0.012)
    states = random_states(rng, 20_000, 1.3)
    edge = []
    for y, v, a, da in states[:2000]:
        safe = guard._bisect(y, v, a, da)
        edge += [(y, v, a, safe), (y, v, a, safe + 2 * guard.da_max / 4096), (y, v, a, -safe)]
    decisions = []
    for y, v, a, da in states + edge:
        want = python_can_stop(guard, y, v, a, da)
        assert sway_can_stop(y, v, a, da, guard.y_limit, guard.da_max, guard.dt) is want
        decisions.append(want)
    assert 0.2 < np.mean(decisions) < 0.8  # both answers are exercised


@needs_kernels
def test_guard_filter_is_the_same_with_and_without_the_kernel(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(7)
    guard = SwayGuard(1.0, 0.1, 0.012)
    states = random_states(rng, 3000, 1.1)
    with_c = [guard.filter(*s) for s in states]
    assert sum(f != s[3] for f, s in zip(with_c, states, strict=True)) > 300  # it acts
    monkeypatch.setattr(kernels, "sway_can_stop", None)
    assert [guard.filter(*s) for s in states] == with_c
    monkeypatch.setattr(kernels, "sway_largest_safe", None)
    assert [guard.filter(*s) for s in states] == with_c


@needs_kernels
def test_sway_largest_safe_is_the_python_bisection_to_the_last_bit() -> None:
    """The search where the guard's test fails, on random states and their mirror images,
    with changes up to twice ``da_max`` (the search caps them): the C value is the Python
    bisection's, bit for bit, at both ends of the interval (``-da_max``: nothing can stop)
    and inside it."""
    rng = np.random.default_rng(8)
    guard = SwayGuard(1.19, 0.1, 0.012)
    limits = (guard.y_limit, guard.da_max, guard.dt)
    got, want = [], []
    for y, v, a, da in random_states(rng, 20_000, 1.3):
        da *= 2.0
        for sign in (1.0, -1.0):
            state = (sign * y, sign * v, sign * a, sign * da)
            want.append(guard._bisect(*state))
            got.append(kernels.sway_largest_safe(*state, *limits))
    assert got == want
    found = np.array(want)
    assert np.mean(found == -guard.da_max) > 0.05
    assert np.mean((found > -guard.da_max) & (found < 0.0)) > 0.05
