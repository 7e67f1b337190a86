"""Run all benchmarks, or the ones named: ``python -m bench [name ...]``.

Each ``bench/bench_<name>.py`` has ``main() -> None`` that prints its numbers and the ratios
against baselines it measures in the same run.
"""

import importlib
import pkgutil
import sys
import time

import bench


def main(argv: list[str]) -> int:
    names = sorted(m.name[len("bench_"):] for m in pkgutil.iter_modules(bench.__path__)
                   if m.name.startswith("bench_"))
    chosen = argv or names
    unknown = sorted(set(chosen) - set(names))
    if unknown:
        sys.stderr.write(f"unknown benchmark(s): {', '.join(unknown)} (known: {', '.join(names)})\n")
        return 2
    for name in chosen:
        print(f"\n=== bench {name} ===", flush=True)
        start = time.perf_counter()
        importlib.import_module(f"bench.bench_{name}").main()
        print(f"(bench {name} took {time.perf_counter() - start:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
