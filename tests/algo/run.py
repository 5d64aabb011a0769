# Runs dual-interpreter test modules under MicroPython (pytest collects the same files under CPython).
#   MICROPYPATH=.:tests/algo micropython -X heapsize=64K tests/algo/run.py test_controller [...]
# Prints one line per test and a closing "N passed, N failed"; exits 1 on any failure.
import sys

passed = failed = 0
for name in sys.argv[1:]:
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
