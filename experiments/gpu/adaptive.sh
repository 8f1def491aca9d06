# Issue "Adaptive action chunking": on aloha_transport_place, demos -> the adaptive policy (MLP
# encoder, paper's heads, K_max 50 so that one network serves every row) -> the sweep of fixed
# chunks 10 / 30 / 50, Frozen K = 25 and the adaptive gate, 1000 episodes each, and the K_t plot;
# ROBUST=1 adds the robustness rows (object moved up to 5 cm / 10 degrees; Gaussian observation
# noise, std OBS_NOISE = 0.002 rad / m: on the CPU 0.01 failed every decoder). results.json of
# each sweep is rewritten after every cell, so a cut run
# keeps what it finished. TRAIN=0 reuses the run of an earlier call on the same warm machine.
#   JOB=adaptive bash experiments/gpu/adaptive.sh
#   JOB=adaptive_robust TRAIN=0 SWEEP=0 PLOT=0 ROBUST=1 bash experiments/gpu/adaptive.sh
#   JOB=adaptive_pusht TASK=pusht DEMOS=1000 bash experiments/gpu/adaptive.sh   (the Push-T rows)
# TASK (transport_place or pusht), DEMOS (200), SECONDS_TRAIN (150), DECODERS, DTYPE (ACT configs), SIZES (chunk classes), CONFIG (TASK; TASK,act
# for the chunk-size head on ACT, TASK,diffusion on a Diffusion Policy), KMAX (50), STEPS (30000); GEN=0 WAIT_DEMOS=1: use the demos another job is
# writing (bundle.sh), waiting for their summary.json (written last).
JOB=${JOB:-adaptive}; . experiments/gpu/common.sh
W=${W:-workdir/gpu}; SECONDS_TRAIN=${SECONDS_TRAIN:-150}; TASK=${TASK:-transport_place}; CONFIG=${CONFIG:-$TASK}
# SIZES=5,10,15: the chunk-size classes of the labels and the head (default the paper's 5..30);
# K_max is then their largest unless KMAX says otherwise, and the run has its own folder
KMAX=${KMAX:-${SIZES:+${SIZES##*,}}}; KMAX=${KMAX:-50}
case $TASK in  # where the demos go
  transport_place) DEMO_DIR=$W/demos_transport ;;
  pusht) DEMO_DIR=$W/demos_pusht_adaptive ;;
  *) echo "unknown TASK '$TASK': valid are transport_place, pusht" | tee -a "$LOG"; exit 2 ;;
esac
# the env and the observation the demos must store, as the training config has them
read -r ENV OBS <<< "$(python -c "from experiments.configs import adaptive; c = adaptive.get_config('$CONFIG'); print(c.env, c.obs_type)")"
[ -n "$OBS" ] || { echo "config '$CONFIG' did not load" | tee -a "$LOG"; exit 2; }
RUN=$W/adaptive_${CONFIG//,/_}${SIZES:+_k${SIZES//,/_}}; N=$JOB  # names what this job brings back under $OUT
DECODERS=${DECODERS:-adaptive,frozen25,open_loop@10,open_loop@30,open_loop@50}
# PREV=<an earlier, cut sweep's results.json>: only the decoders it lacks (none left: no sweep)
if [ -n "${PREV:-}" ] && [ -f "$PREV" ]; then
  cp "$PREV" $OUT/${JOB}_prev_results.json
  DECODERS=$(python -c "import json; done = {c['decoder'] for c in json.load(open('$PREV'))['cells']}; print(','.join(d for d in '$DECODERS'.split(',') if d not in done))")
  echo "### [prev] $PREV has its other decoders; sweeping: '${DECODERS}'" | tee -a "$LOG"
  [ -n "$DECODERS" ] || SWEEP=0
fi
# one network serves every row: its chunk holds K_max actions (Diffusion: horizon - 1 past step,
# a multiple of 4 for the U-Net, so 52 for K_max 50; it keeps its own action_horizon);
# DTYPE=bfloat16: bf16 compute for the ACT backbone (as train_act.sh; parameters stay fp32)
POLICY_FLAGS="--config.policy.horizon=$KMAX --config.policy.action_horizon=$KMAX"
case $CONFIG in
  *diffusion*) POLICY_FLAGS="--config.policy.horizon=$(( (KMAX + 4) / 4 * 4 ))" ;;
  *act*) POLICY_FLAGS="$POLICY_FLAGS ${DTYPE:+--config.policy.dtype=$DTYPE}" ;;
esac
[ -n "${SIZES:-}" ] && POLICY_FLAGS="$POLICY_FLAGS --config.policy.chunk_sizes=($SIZES) --config.chunk_labels.sizes=($SIZES)"
if [ "${TRAIN:-1}" = 1 ]; then
  [ "${GEN:-1}" = 1 ] && stage 150 demos python -m experiments.generate_demos --env=$ENV --num_episodes=${DEMOS:-200} \
    --batch_size=${DEMOS:-200} --seed=0 --obs_type=$OBS --workdir=$DEMO_DIR
  if [ "${WAIT_DEMOS:-0}" = 1 ]; then
    for _ in $(seq 40); do [ -f $DEMO_DIR/summary.json ] && break; sleep 5; done
  fi
  stage $((SECONDS_TRAIN + 150)) train python -m experiments.train --config=experiments/configs/adaptive.py:$CONFIG \
    --config.dataset=$DEMO_DIR --workdir=$RUN --progress=false --config.train.num_steps=${STEPS:-30000} \
    $POLICY_FLAGS \
    --config.train.max_seconds=$SECONDS_TRAIN --config.train.steps_per_call=50 --config.train.log_every=500 \
    --config.train.ckpt_every=5000 --config.eval.episodes=0
  cp $RUN/metrics.jsonl $OUT/metrics_$N.jsonl; cp $DEMO_DIR/chunk_labels.npz $OUT/chunk_labels_$TASK.npz
fi
[ "${SWEEP:-1}" = 1 ] && stage ${SWEEP_LIMIT:-270} sweep python -m experiments.sweep --policy=$RUN --decoders=$DECODERS \
  --noise=0 --episodes=1000 --batch_size=1000 --workdir=$OUT/$N
# both robustness settings in one sweep: their magnitudes are traced, so each decoder's static
# form compiles once for the two (results.json cells carry "setting": pose / obs)
[ "${ROBUST:-0}" = 1 ] && stage ${ROBUST_LIMIT:-420} robust python -m experiments.sweep --policy=$RUN \
  --decoders=${ROBUST_DECODERS:-adaptive,frozen25,open_loop@10,open_loop@30} --settings=pose,obs --init_shift=0.05 \
  --init_yaw_deg=10 --obs_noise=${OBS_NOISE:-0.002} --noise=0 --episodes=1000 --batch_size=1000 --workdir=$OUT/${N}_robust
[ "${PLOT:-1}" = 1 ] && stage 60 plot python -m experiments.plot_chunks --policy=$RUN --episodes=100 --out=$OUT/${N}_plot
echo "### done t=$(( $(date +%s) - T0 ))s" | tee -a "$LOG"
