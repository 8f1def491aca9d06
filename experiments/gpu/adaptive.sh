# Issue "Adaptive action chunking": on aloha_transport_place, demos -> the chunk-size head on ACT
# (K_max 50, so one policy serves every row) -> the sweep of fixed chunks 10 / 30 / 50, Frozen
# K = 25 and the adaptive gate, 1000 episodes each, then the robustness rows (object moved up to
# 5 cm / 10 degrees; Gaussian observation noise) and the K_t plot. results.json of each sweep is
# rewritten after every cell, so a cut run keeps what it finished.
#   JOB=adaptive bash experiments/gpu/adaptive.sh
# DEMOS (100), SECONDS_TRAIN (200), DECODERS, ROBUST=0 skips the robustness rows,
# CONFIG (default transport_place,act; transport_place for the MLP encoder).
JOB=${JOB:-adaptive}; . experiments/gpu/common.sh
W=${W:-workdir/gpu}; SECONDS_TRAIN=${SECONDS_TRAIN:-200}; CONFIG=${CONFIG:-transport_place,act}
RUN=$W/adaptive_${CONFIG//,/_}
DECODERS=${DECODERS:-adaptive,frozen25,open_loop@10,open_loop@30,open_loop@50}
stage 90 demos python -m experiments.generate_demos --env=aloha_transport_place --num_episodes=${DEMOS:-100} \
  --batch_size=${DEMOS:-100} --seed=0 --obs_type=qpos_object --workdir=$W/demos_transport
stage $((SECONDS_TRAIN + 90)) train python -m experiments.train --config=experiments/configs/adaptive.py:$CONFIG \
  --config.dataset=$W/demos_transport --workdir=$RUN --progress=false --config.train.num_steps=100000 \
  --config.train.max_seconds=$SECONDS_TRAIN --config.train.steps_per_call=50 --config.train.log_every=500 \
  --config.train.ckpt_every=2000 --config.eval.episodes=0
cp $RUN/metrics.jsonl $OUT/metrics_adaptive.jsonl
stage ${SWEEP_LIMIT:-200} sweep python -m experiments.sweep --policy=$RUN --decoders=$DECODERS --noise=0 \
  --episodes=1000 --batch_size=1000 --workdir=$OUT/adaptive
stage 60 plot python -m experiments.plot_chunks --policy=$RUN --episodes=100 --out=$OUT/adaptive_plot
if [ "${ROBUST:-1}" = 1 ]; then
  stage 120 robust_pose python -m experiments.sweep --policy=$RUN --decoders=adaptive,open_loop@10 --noise=0 \
    --episodes=1000 --batch_size=1000 --init_shift=0.05 --init_yaw_deg=10 --workdir=$OUT/adaptive_pose
  stage 120 robust_obs python -m experiments.sweep --policy=$RUN --decoders=adaptive,open_loop@10 --noise=0 \
    --episodes=1000 --batch_size=1000 --obs_noise=0.01 --workdir=$OUT/adaptive_obs
fi
echo "### done t=$(( $(date +%s) - T0 ))s" | tee -a "$LOG"
