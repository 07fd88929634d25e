"""A small test runner for the Python tests (no pytest on the build
machines): every module-level function named test_* runs in order, with
a fresh temporary folder as its argument when it takes one. Prints one
line per test and "python: N passed, N failed"; exits 1 on any failure.
tests/test_python.c runs these scripts as part of the suite."""

import inspect
import os
import shutil
import sys
import tempfile
import time
import traceback


def check_close(a, b, rel, what):
    import numpy as np
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    scale = max(np.abs(b).max(), 1e-30)
    err = np.abs(a - b).max() / scale
    if not err <= rel:
        raise AssertionError("%s: relative difference %.3g > %.3g\n  got      %s\n  expected %s"
                             % (what, err, rel, a.ravel()[:6], b.ravel()[:6]))


def expect_raises(cls, fn, *args, contains=None, **kwargs):
    """Calls fn and returns the exception it raised, which must be a cls
    (and whose message must contain `contains`)."""
    try:
        fn(*args, **kwargs)
    except cls as e:
        if contains is not None and contains not in str(e):
            raise AssertionError("%s raised %r, which does not mention %r" % (fn.__name__, str(e), contains))
        return e
    except Exception as e:  # noqa: BLE001 - reported as the wrong exception
        raise AssertionError("%s raised %s(%r), not %s" % (getattr(fn, "__name__", fn), type(e).__name__, str(e),
                                                           cls.__name__))
    raise AssertionError("%s raised nothing, expected %s" % (getattr(fn, "__name__", fn), cls.__name__))


def run(module_globals, argv=None):
    argv = sys.argv[1:] if argv is None else argv
    tests = [(n, f) for n, f in module_globals.items() if n.startswith("test_") and callable(f)]
    tests = [(n, f) for n, f in tests if not argv or any(a in n for a in argv)]
    passed = failed = 0
    for name, fn in tests:
        tmp = tempfile.mkdtemp(prefix="pbdr-py-%s-" % name)
        t0 = time.time()
        try:
            if inspect.signature(fn).parameters:
                fn(tmp)
            else:
                fn()
            passed += 1
            print("ok    %-50s %.2fs" % (name, time.time() - t0), flush=True)
        except Exception:  # noqa: BLE001 - every failure is reported
            failed += 1
            print("FAIL  %-50s %.2fs" % (name, time.time() - t0), flush=True)
            traceback.print_exc(file=sys.stdout)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    print("python: %d passed, %d failed" % (passed, failed), flush=True)
    os._exit(1 if failed else 0)
