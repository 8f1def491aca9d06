"""aloha_jax: imitation learning and decoding on the MJX environments of `envs`.

One folder per stage, imports pointing one way (docs/architecture.md):

    experts/   scripted and planning experts that generate demonstrations
    data/      demo datasets: writing, loading, normalisation, training windows, chunk labels
    policies/  ACT, Diffusion Policy, VQ-BeT, the adaptive-chunking policy (model + config each), nets/
    runs.py    a run folder: config, orbax checkpoint, normaliser; loading and exporting one
    train/     the jitted, data-parallel, resumable trainer
    decoding/  how sampled chunks become actions: open / closed loop, ensembling, EMA, BID, gate
    eval/      the fused rollout, the evaluator, sweep grids, reports, plots, videos, NaN traces
    gym.py     a Gymnasium face of the batched envs and the policies
    utils/     atomic and portable file output, config overrides, intervals, episode seeds, progress,
               video files, multi-process setup, XLA process flags

Entry points (the `experiments` scripts, the benchmarks, the tests) call
`aloha_jax.utils.xla.configure()` before their first JAX computation; the library itself sets no
process-wide flag.
"""
