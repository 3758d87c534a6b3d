"""NumericFunction: a CasADi Function on numpy buffers gives what a plain CasADi call gives."""

import pickle
import sys
import threading

import casadi as ca
import numpy as np
import pytest

from sma_lab._casadi_eval import NumericFunction


def _f():
    x = ca.SX.sym("x", 3)
    M = ca.SX.sym("M", 2, 3)
    return ca.Function("f", [x, M], [ca.mtimes(M, x), ca.jacobian(ca.vertcat(x[0] * x[1], x[2]), x)],
                       ["x", "M"], ["y", "J"])


def test_results_equal_a_plain_call_to_the_last_bit_with_sparse_outputs_densified():
    f = _f()
    rng = np.random.default_rng(0)
    x, M = rng.normal(size=3), rng.normal(size=(2, 3))  # a matrix argument: column order matters
    y, J = NumericFunction(f)(x, M)
    y0, J0 = (np.asarray(v) for v in f(x, M))
    assert y.shape == (2, 1) and J.shape == (2, 3)
    assert np.array_equal(y, y0) and np.array_equal(J, J0)  # J has structural zeros


def test_named_calls_reset_what_they_do_not_give_to_the_defaults():
    x = ca.SX.sym("x")
    nlp = {"x": x, "f": (x - 2.0) ** 2}
    solver = NumericFunction(ca.nlpsol("s", "ipopt", nlp, {"print_time": False,
                                                           "ipopt": {"print_level": 0, "sb": "yes"}}))
    assert solver(x0=0.0, ubx=1.0)["x"].item() == pytest.approx(1.0, abs=1e-6)
    assert solver.stats()["success"]
    assert solver(x0=0.0)["x"].item() == pytest.approx(2.0, abs=1e-6)  # ubx back to +inf
    with pytest.raises(ValueError, match="no input 'x1'"):
        solver(x1=0.0)


def test_scalars_and_a_column_for_a_mapped_input_are_spread_as_casadi_does():
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 2)
    g = ca.Function("g", [x, p], [ca.dot(x, p)]).map(3)
    X, P = np.arange(6.0).reshape(2, 3), np.array([1.0, -1.0])
    assert np.array_equal(NumericFunction(g)(X, P), np.asarray(g(X, P)))
    assert np.array_equal(NumericFunction(g)(1.0, P), np.asarray(g(1.0, P)))
    with pytest.raises(ValueError, match="needs 6 values, got 4"):
        NumericFunction(g)(np.ones(4), P)


def test_every_kind_of_vector_argument_gives_the_plain_call_and_a_wrong_size_is_refused():
    # float64 vectors take a shortcut past the conversion; ints, lists and views must agree with it
    nf, f = NumericFunction(_f()), _f()
    M = np.arange(6.0).reshape(2, 3)
    want = np.asarray(f([1.0, 2.0, 3.0], M)[0])
    strided = np.array([1.0, 9.0, 2.0, 9.0, 3.0])[::2]
    for x in (np.array([1.0, 2.0, 3.0]), np.array([1, 2, 3]), [1, 2, 3], strided,
              np.array([1.0, 2.0, 3.0], dtype=np.float32), np.array([[1.0], [2.0], [3.0]])):
        assert np.array_equal(nf(x, M)[0], want), x
    with pytest.raises(ValueError, match="input 'x' needs 3 values, got 4"):
        nf(np.ones(4), M)


def test_the_outputs_are_copies_and_the_function_pickles():
    nf = NumericFunction(_f())
    M = np.eye(2, 3)
    y1, _ = nf(np.array([1.0, 2.0, 3.0]), M)
    nf(np.array([5.0, 5.0, 5.0]), M)
    assert y1.ravel().tolist() == [1.0, 2.0]  # not overwritten by the next call
    again = pickle.loads(pickle.dumps(nf))
    assert np.array_equal(again(np.array([1.0, 2.0, 3.0]), M)[0], y1)


def test_threads_sharing_one_function_each_get_their_own_result():
    nf = NumericFunction(_f())
    M = np.eye(2, 3)
    bad = []

    def work(k):
        for i in range(3000):  # without the lock, ~80 of these 12,000 calls come back wrong here
            v = float(k * 10000 + i)
            y, _ = nf(np.array([v, -v, 0.0]), M)
            if y.ravel().tolist() != [v, -v]:
                bad.append((k, i))

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as the interpreter can
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(interval)
    assert bad == []


def test_a_sparse_input_is_refused_by_name():
    x = ca.SX.sym("x", ca.Sparsity.lower(2))
    with pytest.raises(ValueError, match="input 'i0' of h is sparse"):
        NumericFunction(ca.Function("h", [x], [ca.sumsqr(x)]))
