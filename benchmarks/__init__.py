"""Speed and accuracy measurements of fe_envs; each benchmark writes a JSON result and, where it fits, a PNG.

Run one from the repository root as a module, e.g. ``python -m benchmarks.env_speed --quick``; its
module docstring says what it measures, its options and its output keys. The shared parts:

- ``benchmarks._timing``: the one timing harness (interleaved, optionally shuffled repetitions, wall
  and CPU clocks, medians and paired ratios);
- ``benchmarks._output``: the facts recorded beside every result (machine, versions, git revision) and
  atomic writing of JSON, text and figures;
- ``benchmarks._report``: figures and Markdown tables of results over seeds;
- ``benchmarks._agent_runs``: launching the agents as subprocesses and reading their summaries;
- ``benchmarks._sizing``: parameter counts, and the width of an MLP matched to a parameter count.
"""
