"""jaxloc's experiments, benchmarks and report (``python -m experiments.run``, ``.bench``,
``.report``).

Importing the package turns off XLA's concurrency-optimized CPU scheduler unless
``XLA_FLAGS`` already sets it: with jax 0.10.2 it can deadlock a large batched program on
the CPU (for example, 30,000 vmapped ``jaxloc.solvers.range_fix`` fixes hang in
``block_until_ready`` with every thread waiting). The flag is read when JAX first starts
its CPU backend, so it applies when nothing has run on JAX before the import.
"""

import os

_SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"
if _SCHEDULER_FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_SCHEDULER_FLAG}=false".strip()
