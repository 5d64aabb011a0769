# Runs dual-interpreter test modules under MicroPython (pytest collects the same files under CPython).
#   MICROPYPATH=.:tests/algo micropython -X heapsize=64K tests/algo/run.py [--controller NAME] test_controller [...]
# --controller: a module marked ONCE_PER_CONTROLLER checks that controller alone (default: every
# registered one). CI runs these through tools/micropython_tests.py (shared_algo as .mpy, each
# module and each controller in an interpreter of its own, with 15 % of the heap to spare).
# Prints one line per test and a closing "N passed, N failed"; exits 1 on any failure.
import sys

args = sys.argv[1:]
if args[:1] == ["--controller"]:
    import controllers_under_test
    controllers_under_test.ONLY = args[1]
    args = args[2:]
passed = failed = 0
for name in args:
    mod = __import__(name)
    for attr in sorted(dir(mod)):
        if not attr.startswith("test_"):
            continue
        fn = getattr(mod, attr)
        try:
            fn()
            passed += 1
            print("PASS", name, attr)
        except Exception as e:
            failed += 1
            print("FAIL", name, attr, repr(e))
            sys.print_exception(e)
print("micropython: %d passed, %d failed" % (passed, failed))
sys.exit(1 if failed else 0)
