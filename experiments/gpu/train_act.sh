# Issue "Policy learning": ACT (state observations) on transfer cube and insertion from 50
# scripted demos each, trained within one device call, evaluated on 1000 episodes each; then
# training throughput (fp32 vs bf16) of the ACT image, ACT state and Diffusion models.
#   JOB=train_act bash experiments/gpu/train_act.sh
# NUM_STEPS: the cosine schedule's length (set it to what SECONDS_TRAIN reaches, so that the rate
# decays within the call); DEMOS: expert episodes attempted (default 50, ACT's count); DTYPE=bfloat16: bf16 compute (parameters stay fp32).
# TASKS="transfer_cube" SECONDS_TRAIN=240 THROUGHPUT=0 SWEEP=1: one task with more training, then
# its decoder sweep instead of the throughput table (ACT's chunk 1 / 10 / 50 / 100 open loop,
# temporal ensembling, EMA on 1000 episodes). The run keeps its step-WEAK_STEP checkpoint as BID's
# weak policy: measure.sh runs BID on it (z from the prior, 30 ACT samples per step).
JOB=${JOB:-train_act}; . experiments/gpu/common.sh
W=${W:-workdir/gpu}; SECONDS_TRAIN=${SECONDS_TRAIN:-130}; PEAK=${PEAK:-790}
for t in ${TASKS-transfer_cube insertion}; do  # TASKS="" trains nothing (a sweep of an earlier call's run)
  # demos made on the calling machine and carried (workdir/gpu/demos_<task>) save the ~55 s; 500 demos took
  # 54 s with the card alone and over 120 s beside three other jobs (bundle.sh, 2026-12-16), hence 240
  [ -f $W/demos_$t/demos.npz ] && echo "### [demos_$t] carried: $(cat $W/demos_$t/summary.json)" | tee -a "$LOG" ||
  stage ${DEMOS_LIMIT:-240} demos_$t python -m experiments.generate_demos --env=aloha_$t --num_episodes=${DEMOS:-50} --batch_size=$(( ${DEMOS:-50} < 500 ? ${DEMOS:-50} : 500 )) --seed=0 --obs_type=qpos_object --workdir=$W/demos_$t
  # + 300 s: the update's compile (~100 s with two such jobs on one H100 host, not counted in
  # max_seconds) and the 1000-episode evaluation (its compile + 400 steps)
  stage $((SECONDS_TRAIN + 300)) train_act_$t python -m experiments.train --config=experiments/configs/act_aloha.py:$t \
    --config.dataset=$W/demos_$t --workdir=$W/act_$t --progress=false \
    --config.train.num_steps=${NUM_STEPS:-20000} --config.train.max_seconds=$SECONDS_TRAIN ${DTYPE:+--config.policy.dtype=$DTYPE} --config.train.steps_per_call=50 \
    --config.train.log_every=500 --config.train.ckpt_every=1000 --config.train.keep_steps="(${WEAK_STEP:-2000},)" --config.eval.episodes=1000 --config.eval.batch_size=1000
  cp $W/act_$t/metrics.jsonl $OUT/metrics_act_$t.jsonl; cp $W/act_$t/eval.json $OUT/eval_act_$t.json
  # the same policy from its training demos' initial states: success there and not on fresh resets
  # means it memorised rather than generalised (TRAIN_RESETS=0 skips)
  R=${TRAIN_RESETS:-50}; [ "$R" -gt 0 ] && stage 150 eval_train_resets_$t python -m experiments.evaluate --workdir=$W/act_$t \
    --episodes=$R --batch_size=$R --init_from=$W/demos_$t && cp $W/act_$t/eval_init_from.json $OUT/eval_train_resets_act_$t.json
done
# ACT decoders on transfer cube (issue "Decoding strategies"); SWEEP_DECODERS / SWEEP_NOISE pick the grid.
[ "${SWEEP:-0}" = 1 ] && stage ${SWEEP_LIMIT:-240} sweep_act_cube python -m experiments.sweep --policy=$W/act_transfer_cube \
  --decoders=${SWEEP_DECODERS:-open_loop,temporal_ensemble,open_loop@10,open_loop@50,open_loop@1,ema} --noise=${SWEEP_NOISE:-0} \
  --episodes=1000 --batch_size=1000 --workdir=$OUT/act_transfer_cube
[ "${THROUGHPUT:-1}" = 1 ] && stage 120 train_throughput python -m benchmarks.train_throughput --models=act_image,act_state,dp_state --peak_tflops=$PEAK
echo "### done t=$(( $(date +%s) - T0 ))s" | tee -a "$LOG"
