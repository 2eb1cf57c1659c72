"""Hidden-parameter system identification on fe/HalfCheetahHiP-v0: the paper's Figure 4 and its ablations.

Usage:
    python -m benchmarks.sysid [--scale cpu|paper|tiny] [--budget equal_data|paper_data] [--device cpu|cuda]
                                 [--seeds 3] [--steps N] [--points D] [--ablation basis|examples]
                                 [--models mlp,transformer,...] [--eval-examples 1000,5000,max] [--partial]
                                 [--out-dir benchmarks/results] [--threads 1] [--replot RESULT.json]
                                 [--cache-dir runs/sysid_cache] [--train-seeds 0,1]

Predict a transition Δobs = f(obs, action) of dynamics the model has not seen, given example transitions
of those dynamics. Every model gets the same data (one dataset from ``fe_envs.collect``: all functions
share their (state, action) inputs), the same batches (all models of a seed train in lockstep on the
same functions and points), the same number of Adam steps (lr 1e-3, gradient norm clipped to 1) and
the same seeds (initialisation and batch order; the dataset is fixed):

- ``mlp``: no example data; learns the mean transition function (``MLPRegressor``).
- ``transformer``: example (x, y) pairs embedded into the encoder side of a transformer, query x into
  the decoder side, a linear head (no positional encodings, as in the paper); limited to ``tf_examples``
  example pairs, as the paper's was by memory.
- ``fe_inner_product``: the paper's FE, c = ⟨f, g⟩ (Eq. 4), ``per_output`` layout.
- ``fe_inner_product_ortho``: the same, its basis made near-orthonormal under the training inputs before
  training (``FunctionEncoder.orthonormalize_``): without it the inner-product loss plateaus while the
  basis learns its own scale.
- ``fe_least_squares``: c = (G + λI)⁻¹⟨f, g⟩ (the authors' later method).
- ``fe_mlp``: FE + MLP (residual): an average-function MLP plus a least-squares FE on the rest.
- ``oracle``: an MLP given the 14 true hidden ratios as extra inputs.

The MLP, the oracle and the transformer are sized to the FE's parameter count (``mlp_hidden`` and the
transformer's feed-forward width), except at ``--scale paper``, which uses the paper's widths.

Every MSE is in one unit for all models: Δobs divided by the training functions' per-dimension standard
deviation. Held-out error is measured on test functions (in distribution, never trained on) and on
fe/HalfCheetahHiP-OOD-v0 functions (every ratio outside its training range): the FE variants get
``eval_examples`` example points per function, the transformer its ``tf_examples``, and every model is
scored on the same ``eval_queries`` other points. Time per step is measured in lockstep, each step's
models in a shuffled order, so a busy machine slows all of them alike; ratios are the median over steps
of time(model) / time(mlp) at the same step.

Learning curves (held-out MSE on ``curve_functions`` functions at steps 1, 2, 5, 10, 15 and every
``eval_every``) say whether a model has converged: ``converged`` compares the median curve at 80% of the
steps with its end (under 5% gain: converged). The rollout (``benchmarks.sysid.rollout``) steps every
trained model forward ``rollout_horizon`` steps from held-out states with the true actions.

``--budget paper_data`` (docs/sysid.md) gives the FE the paper's 5,000 examples per function (training
and evaluation) and the transformer the paper's 200, with equal-data controls (``fe_inner_product_equal``,
``fe_least_squares_equal``: FEs trained on the transformer's examples and queries) in the same lockstep
run, for up to 3,000 steps or until every curve has flattened, checkpointing every 50 steps; ``--partial``
writes the result of an unfinished run from its checkpoint. ``--eval-examples`` scores every FE again with
each number of evaluation examples (the same functions and queries). ``python -m benchmarks.sysid.budgets``
puts both budgets side by side.

``--points D`` collects D shared inputs per function instead of the scale's (the paper had 200,000, the
cpu scale has 20,000): the test of whether a model's error at new states comes from having seen too few.

Trained models are cached per (scale, points, budget, model, seed, steps) in ``--cache-dir`` and loaded
instead of retrained, so an interrupted run resumes and the seeds can train in parallel processes:
``--train-seeds 0``, ``--train-seeds 1``, ... fill the cache, then one run without it collects them.

``--ablation basis`` trains FE variants for several numbers of basis functions, ``--ablation examples``
for several numbers of example points (used for training and evaluation alike), each beside the
transformer, for ``ablation_steps`` (the paper ablated after half its steps: 500 at ``--scale paper`` and
at CPU scale).

Outputs, in ``--out-dir``: sysid.json, sysid.png (MSE against step: median, shaded min–max) and sysid.md
(the table); ablation_basis.json/.png and ablation_examples.json/.png. File names get ``_<scale>`` except
at ``--scale cpu``, ``_<N>steps`` with ``--steps``, ``_<D>points`` with ``--points`` and the model names
with ``--models``, so that only the default run writes the canonical files.

JSON keys (sysid.json):
    meta: date, python, platform, cpu, cpu_count, numpy, torch, torch_threads, device, scale, n_steps,
        load_average_start, load_average_end, command, wall_s, collect_s,
        git {revision, fe_envs_code_modified}
    scale: the sizes used (see ``Scale``)
    data: train_functions, test_functions, ood_functions, points_per_function, y_std
    seeds: the seeds
    models: {name: {label, parameters, config (the FE's constructor arguments, the baselines' sizes),
        test_mse, ood_mse (lists over seeds), test_mse_summary,
        ood_mse_summary ({median, min, max}), seconds_per_step, cpu_seconds_per_step (median over
        steps, per seed), time_ratio_to_mlp, cpu_time_ratio_to_mlp ({median, min, max} over seeds),
        curve: {steps, test_mse, ood_mse (seeds × steps, on the curve subset)},
        converged: {last_fifth_gain, converged}, steps_trained (per seed), partial,
        at_1000_steps (runs longer than the paper's 1,000 steps: {examples: {test, new_states, ood and
        their _summary}}), steps_to_mse_0.5 (first curve step of the median at or
        below 0.5, None if never), orthonormality_gap (FE only, per seed: the Gram matrix's mean squared
        distance from I on the training inputs)}}
    ratios: {<fe model>_to_transformer for every FE model (median test MSE over median test MSE, and the
        same for OOD under ``ood``), rollout_<horizon>_to_mlp: {model: median error at the horizon over
        the MLP's}}
    rollout: {horizon, functions, starts, unit, models: {name: {label, error (seeds × horizon),
        error_at_horizon_summary}}, error_at_horizon_to_mlp,
        error_to_mlp_at {"1", "10", "<horizon>": {model: ratio}}}
    paper: the paper's figures at 1000 steps, for comparison
    evaluation_examples (with --eval-examples): counts, models: {name: {label, <examples>: {test,
        new_states, ood (per seed) and their _summary}}}
    budgets (written by benchmarks.sysid.budgets, sysid.json only): see that module
ablation_<axis>.json: meta, scale, data, seeds, ablation_steps, axis, values, models: {name: {label,
    configs (per value), test_mse (values × seeds), summary (per value: {median, min, max})}},
    transformer: {test_mse (per seed), summary, examples, config}
"""

# The parts: config (scales, constants, the dataset), models, training (the two experiments), report.
