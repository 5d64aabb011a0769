import pathlib
import sys

# dual-interpreter test modules import each other by bare name, as on MicroPython
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent / "algo"))
