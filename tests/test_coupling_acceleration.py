"""The accelerations of coupling.acceleration on a linear fixed point u = H(x) = A x + b whose
plain iteration diverges (A has an eigenvalue -3, as an added-mass interface's Jacobian has one
below -1), and the fallback chain they step down."""
import numpy as np
import pytest

from coupling.acceleration import FALLBACK, IQNILS, IQNIMVJ, Chain, Secants
from coupling.config import CouplingConfig

SHAPE = (6, 2)                    # 6 interface nodes x 2 components, as the schemes hold them
N = 12
TOL = 1e-8


def operator(seed=0):
    """A symmetric A with eigenvalues from -3 to 0.5 and a random b: H(x) = A x + b."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((N, N)))
    A = Q @ np.diag(np.linspace(-3.0, 0.5, N)) @ Q.T
    return A


def H_of(A, b):
    return lambda x: (A @ x.ravel() + b).reshape(SHAPE)


def _iterate(H, x0, next_guess, kmax):
    """A window's iterations as SerialImplicit runs them: solve, residual (|r| against the
    first guess's |r_1|), converged?, the next guess. Returns (iterations, H(x), residuals)."""
    x, log = x0.copy(), []
    for k in range(1, kmax + 1):
        u = H(x)
        r = u - x
        if k == 1:
            scale = float(np.linalg.norm(r))
        log.append(float(np.linalg.norm(r)) / scale)
        if log[-1] <= TOL or not np.isfinite(log[-1]) or k == kmax:
            break
        x = next_guess(x, r, u, log)
    return k, u, log


def window(chain, H, x0, kmax=200):
    """One coupling window on the chain."""
    chain.start_window(1e-3)
    k, u, log = _iterate(H, x0, chain.next_guess, kmax)
    chain.end_window(log[-1] <= TOL)
    return k, u, log


def chain(acc, **kw):
    return Chain(CouplingConfig(acceleration=acc, **kw))


def exact(A, b):
    return np.linalg.solve(np.eye(N) - A, b).reshape(SHAPE)


def test_plain_iteration_diverges_and_constant_relaxation_below_its_bound_converges():
    """x <- x + omega r converges only for omega < 2/(1 + 3) = 0.5 here."""
    A = operator()
    b = np.random.default_rng(1).standard_normal(N)
    H, x0 = H_of(A, b), np.zeros(SHAPE)
    k, _, log = window(chain("none"), H, x0, kmax=30)
    assert k == 30 and log[-1] > 10.0 * log[0]                  # omega = 1 diverges
    k, u, log = window(chain("constant", initial_relaxation=0.4), H, x0)
    assert log[-1] <= TOL and k <= 120
    np.testing.assert_allclose(u, exact(A, b), rtol=0, atol=1e-6)


def test_aitken_converges_and_carries_its_omega():
    A = operator()
    rng = np.random.default_rng(2)
    c = chain("aitken", initial_relaxation=0.5)
    b = rng.standard_normal(N)
    k, u, log = window(c, H_of(A, b), np.zeros(SHAPE))
    assert log[-1] <= TOL and k <= 60
    np.testing.assert_allclose(u, exact(A, b), rtol=0, atol=1e-6)
    w_last = c.head.omega_last
    assert w_last == c.head.omega and 0.0 < w_last < 0.5        # the window's final omega
    c.start_window(1e-3)
    x0, r = np.zeros(SHAPE), np.ones(SHAPE)
    np.testing.assert_array_equal(c.next_guess(x0, r, r, [1.0]), x0 + w_last * r)


def member_window(acc, secants, H, x0, kmax=200):
    """One window on the acceleration ``acc`` alone (no fallback), the secant pairs recorded
    as the chain records them."""
    secants.start_window(False)
    acc.start_window(False)

    def next_guess(x, r, u, log):
        secants.add(r, u)
        x = acc.next_guess(x, r, u, secants)
        assert x is not None                                   # no step past the bound here
        return x
    k, u, log = _iterate(H, x0, next_guess, kmax)
    secants.end_window()
    acc.end_window(log[-1] <= TOL, True, secants)
    return k, u, log


def test_iqn_ils_converges_and_with_every_secant_is_exact_after_n():
    """With every secant kept (no filter) IQN-ILS is exact on a linear H once it has N
    independent pairs: N + 2 solves; the default filter drops the newest, small secants and
    takes longer, still well below constant relaxation."""
    A = operator()
    b = np.random.default_rng(3).standard_normal(N)
    acc = IQNILS(0.5)
    k, u, log = member_window(acc, Secants(4), H_of(A, b), np.zeros(SHAPE))
    assert log[-1] <= TOL and k <= 3 * N
    np.testing.assert_allclose(u, exact(A, b), rtol=0, atol=1e-6)
    acc.FILTER = 1e-12
    k, u, log = member_window(acc, Secants(4), H_of(A, b), np.zeros(SHAPE))
    assert log[-1] <= TOL and k <= N + 2
    np.testing.assert_allclose(u, exact(A, b), rtol=0, atol=1e-6)


def test_iqn_imvj_carries_the_jacobian_to_the_next_window():
    """The second window (another b, the same A) starts with the first's J: far fewer
    iterations; a change of dt forgets J."""
    A = operator()
    rng = np.random.default_rng(4)
    acc, sec = IQNIMVJ(0.5), Secants(0)
    b = rng.standard_normal(N)
    k1, u, log = member_window(acc, sec, H_of(A, b), np.zeros(SHAPE))
    assert log[-1] <= TOL and k1 <= 3 * N and acc.J is not None
    b2 = b + 0.1 * rng.standard_normal(N)
    k2, u2, log = member_window(acc, sec, H_of(A, b2), u)
    assert log[-1] <= TOL and 2 * k2 <= k1
    np.testing.assert_allclose(u2, exact(A, b2), rtol=0, atol=1e-6)
    acc.start_window(True)
    assert acc.J is None


@pytest.mark.parametrize("acc", ["iqn-ils", "iqn-imvj"])
def test_the_chain_converges_on_the_linear_problem(acc):
    """As the scheme runs them, with the fallback rule (a rise does happen on this H:
    r_{k+1} = A r~ for the secant model's residual r~, and |A| = 3)."""
    A = operator()
    b = np.random.default_rng(5).standard_normal(N)
    c = chain(acc)
    k, u, log = window(c, H_of(A, b), np.zeros(SHAPE))
    assert log[-1] <= TOL and k <= 4 * N
    np.testing.assert_allclose(u, exact(A, b), rtol=0, atol=1e-6)


def test_the_fallback_chain_is_followed_on_a_rise_from_the_third_residual():
    assert FALLBACK == {"iqn-imvj": "iqn-ils", "iqn-ils": "aitken"}
    c = chain("iqn-imvj")
    assert list(c.members) == ["iqn-imvj", "iqn-ils", "aitken"]
    assert list(chain("iqn-ils").members) == ["iqn-ils", "aitken"]
    assert list(chain("aitken").members) == ["aitken"]
    rng = np.random.default_rng(6)
    c.start_window(1e-3)
    c.members["iqn-imvj"].J = np.zeros((N, N))                  # a J to drop
    x, active = np.zeros(SHAPE), []
    logs = ([1.0], [1.0, 2.0], [1.0, 2.0, 1.5], [1.0, 2.0, 1.5, 1.6], [1.0, 2.0, 1.5, 1.6, 1.7])
    for log in logs:
        u = rng.standard_normal(SHAPE)
        x = c.next_guess(x, u - x, u, log)
        active.append(c.active.name)
    # the second residual above the first does not count; the third and later rises step down
    assert active == ["iqn-imvj", "iqn-imvj", "iqn-imvj", "iqn-ils", "aitken"]
    assert c.counters() == dict(iqn_fallbacks=1, qn_step_rejects=0, imvj_restarts=1)
    assert c.members["iqn-imvj"].J is None
    c.end_window(True)                                          # the window did not end on IMVJ
    assert c.members["iqn-imvj"].J is None and len(c.secants.history) == 1
    c.start_window(1e-3)
    assert c.active.name == "iqn-imvj"                          # each window starts at the head


def test_a_window_without_a_jacobian_gets_two_chances_on_iqn_ils():
    """IMVJ without J steps as IQN-ILS; its first rise goes on with IQN-ILS without counting a
    restart, the second hands the window to Aitken."""
    c = chain("iqn-imvj")
    c.start_window(1e-3)
    rng = np.random.default_rng(7)
    x = np.zeros(SHAPE)
    for log in ([1.0], [1.0, 0.5], [1.0, 0.5, 0.6], [1.0, 0.5, 0.6, 0.7]):
        u = rng.standard_normal(SHAPE)
        x = c.next_guess(x, u - x, u, log)
    assert c.active.name == "aitken"
    assert c.counters() == dict(iqn_fallbacks=1, qn_step_rejects=0, imvj_restarts=0)


def test_a_step_past_the_limit_steps_down_once_counted():
    """An IQN-ILS step from a secant that extrapolates (V = r/100, W = 10 u) is past
    QN_STEP_LIMIT |r|: Aitken takes the iteration from omega_0, one rejection counted."""
    c = chain("iqn-ils", initial_relaxation=0.3)
    c.start_window(1e-3)
    rng = np.random.default_rng(8)
    x0, u, r = (rng.standard_normal(SHAPE) for _ in range(3))
    c.secants.history = [([r / 100.0], [10.0 * u])]
    step = c.head.step(r, u, c.secants)
    assert np.linalg.norm(step - u) > IQNILS.STEP_LIMIT * np.linalg.norm(r)
    x = c.next_guess(x0, r, u, [1.0])
    assert c.active.name == "aitken" and c.omega == 0.3
    np.testing.assert_array_equal(x, x0 + 0.3 * r)
    assert c.summary() == dict(iqn_fallbacks=1, qn_step_rejects=1)


@pytest.mark.parametrize("acc", ["aitken", "iqn-ils", "iqn-imvj"])
def test_checkpoint_and_restore_give_the_same_guesses(acc):
    A = operator()
    rng = np.random.default_rng(9)
    b = rng.standard_normal(N)
    c = chain(acc)
    _, u, _ = window(c, H_of(A, b), np.zeros(SHAPE))
    d = c.checkpoint()
    assert set(d) <= set(Chain.STATE)
    twin = chain(acc)
    twin.restore(d)
    b2 = b + 0.1 * rng.standard_normal(N)
    ka, ua, la = window(c, H_of(A, b2), u)
    kb, ub, lb = window(twin, H_of(A, b2), u)
    assert (ka, la) == (kb, lb)
    np.testing.assert_array_equal(ua, ub)
