# Several accuracy jobs side by side on one GPU, so that one device call (and one machine start)
# serves them all: the small models leave most of the card idle. Timings measured this way share
# the card and are NOT published; throughput jobs (measure.sh) run alone.
# Each job keeps its own log (<job>.log) and stage limits; this script waits for all and packs
# what they wrote into $OUT/bundle.tgz (common.sh, PACK).
#   JOB=bundle bash experiments/gpu/bundle.sh
# Measured (H100, 2026-12-13): 50 ALOHA demos take ~70 s, ACT's update compiles for ~100 s when
# two jobs compile at once; so one 600 s call gives ACT ~120 s of training plus its evaluation, and
# the decoder sweeps need the next call on the warm machine (train_act.sh SWEEP=1 with TASKS="").
# ACT_DEMOS: the ACT jobs' demo count (50); ADAPTIVE_ROBUST=0: the adaptive job leaves its robustness rows to
# adaptive_robust.
# JOBS: which of act_cube, act_insertion, adaptive, adaptive_act (default these four), adaptive_pusht, adaptive_pusht_dp, adaptive_pusht_dp_k15, dp_pusht,
# sweep_pusht, sweep_pusht_step, or the next
# call's act_sweep, act_bid, adaptive_robust, adaptive_act_rest, adaptive_pusht_dp_rest (ACT_SWEEP=0 leaves act_cube's sweep to act_sweep); LIMIT: seconds
# for each job (570, so that the device call of 600 s ends with the logs written).
JOB=${JOB:-bundle}; PACK=${PACK:-1}; . experiments/gpu/common.sh
export SKIP_INSTALL=1 XLA_PYTHON_CLIENT_MEM_FRACTION=${MEM_FRACTION:-0.2}
W=${W:-workdir/gpu}; export W
JOBS=${JOBS:-act_cube act_insertion adaptive adaptive_act}
run_job() {  # NAME ENV=VALUE... SCRIPT: one job in the background with its own environment
  local name=$1; shift
  ( export JOB=$name; timeout ${LIMIT:-570} env "${@:1:$#-1}" bash "${@: -1}" > "$OUT/$name.stdout" 2>&1 ) &
}
for j in $JOBS; do
  case $j in
    act_cube) run_job act_cube DEMOS=${ACT_DEMOS:-50} TASKS=transfer_cube SWEEP=${ACT_SWEEP:-1} THROUGHPUT=0 SECONDS_TRAIN=${ACT_SECONDS:-120} experiments/gpu/train_act.sh ;;
    act_insertion) run_job act_insertion DEMOS=${ACT_DEMOS:-50} TASKS=insertion THROUGHPUT=0 SECONDS_TRAIN=${ACT_SECONDS:-120} experiments/gpu/train_act.sh ;;
    adaptive) run_job adaptive ROBUST=${ADAPTIVE_ROBUST:-1} SECONDS_TRAIN=${ADAPTIVE_SECONDS:-110} experiments/gpu/adaptive.sh ;;
    # the chunk-size head on ACT: waits for the adaptive job's demos instead of writing them too
    adaptive_act) run_job adaptive_act CONFIG=transport_place,act SECONDS_TRAIN=${ADAPTIVE_SECONDS:-110} STEPS=${ACT_ADAPTIVE_STEPS:-30000} \
      $([[ " $JOBS " == *" adaptive "* ]] && echo GEN=0 WAIT_DEMOS=1 PLOT=0) experiments/gpu/adaptive.sh ;;
    # Push-T's rows of the comparison: its own demos (1000), the adaptive MLP policy, the same sweep
    adaptive_pusht) run_job adaptive_pusht TASK=pusht DEMOS=1000 SECONDS_TRAIN=${ADAPTIVE_SECONDS:-110} experiments/gpu/adaptive.sh ;;
    # the same rows with the head on a Diffusion Policy (multimodal: the MLP averages Push-T's two
    # pushing strategies); shares adaptive_pusht's demos when both run
    adaptive_pusht_dp) run_job adaptive_pusht_dp TASK=pusht DEMOS=1000 CONFIG=pusht,diffusion STEPS=40000 \
      SECONDS_TRAIN=${DP_SECONDS:-300} $([[ " $JOBS " == *" adaptive_pusht "* ]] && echo GEN=0 WAIT_DEMOS=1) experiments/gpu/adaptive.sh ;;
    # the same with chunk classes {5, 10, 15}: K_max 15 is the Diffusion Policy's usual horizon 16
    # (bid_pusht.md: 0.674 at chunk 8), where K_max 50 (horizon 52) reached 0.340 at best
    adaptive_pusht_dp_k15) run_job adaptive_pusht_dp_k15 TASK=pusht DEMOS=1000 CONFIG=pusht,diffusion SIZES=5,10,15 STEPS=40000 \
      DECODERS=adaptive,frozen10,open_loop@5,open_loop@8,open_loop@10,open_loop@15 SECONDS_TRAIN=${DP_SECONDS:-300} \
      $([[ " $JOBS " == *" adaptive_pusht "* || " $JOBS " == *" adaptive_pusht_dp "* ]] && echo GEN=0 WAIT_DEMOS=1) experiments/gpu/adaptive.sh ;;
    # Diffusion Policy on Push-T and its weak checkpoint, exported (the Push-T sweep's policies)
    dp_pusht) run_job dp_pusht SECONDS_TRAIN=${DP_SECONDS:-300} experiments/gpu/train_pusht.sh ;;
    # the decoder x noise sweep of those two (this call's dp_pusht must have finished: the next call,
    # or carried exports), with each action-noise model
    sweep_pusht) run_job sweep_pusht NOISE_MODEL=chunk experiments/gpu/sweep_pusht.sh ;;
    sweep_pusht_step) run_job sweep_pusht_step NOISE_MODEL=step experiments/gpu/sweep_pusht.sh ;;
    # follow-ups on the warm machine that ran the jobs above (their runs are still in $W):
    act_sweep) run_job act_sweep TASKS="" SWEEP=1 THROUGHPUT=0 SWEEP_LIMIT=${ACT_SWEEP_LIMIT:-240} experiments/gpu/train_act.sh ;;
    act_bid) run_job act_bid XLA_PYTHON_CLIENT_MEM_FRACTION=0.3 ENV_THR=0 EVAL_THR=0 TRAIN_THR=0 BID_LIMIT=${BID_LIMIT:-400} experiments/gpu/measure.sh ;;
    adaptive_robust) run_job adaptive_robust TRAIN=0 SWEEP=0 PLOT=0 ROBUST=1 experiments/gpu/adaptive.sh ;;
    # the next call's rest of a job above that its limit cut: the sweep's decoders missing from the
    # cut call's results.json (still in its staging folder), the robustness rows, the K_t plot
    adaptive_act_rest) run_job adaptive_act_rest CONFIG=transport_place,act TRAIN=0 PREV=/tmp/stage_bundle/adaptive_act/results.json \
      ROBUST=1 ROBUST_DECODERS=adaptive,frozen25,open_loop@10,open_loop@30,open_loop@50 experiments/gpu/adaptive.sh ;;
    adaptive_pusht_dp_rest) run_job adaptive_pusht_dp_rest TASK=pusht CONFIG=pusht,diffusion TRAIN=0 \
      PREV=/tmp/stage_bundle/adaptive_pusht_dp/results.json experiments/gpu/adaptive.sh ;;
    *) echo "unknown job '$j': valid are act_cube, act_insertion, adaptive, adaptive_act, adaptive_pusht, adaptive_pusht_dp, adaptive_pusht_dp_k15, dp_pusht, sweep_pusht, sweep_pusht_step, act_sweep, act_bid, adaptive_robust, adaptive_act_rest, adaptive_pusht_dp_rest" | tee -a "$LOG"; exit 2 ;;
  esac
done
wait
# the stage lines and results of every job, for the device call's reply
for j in $JOBS; do
  echo "=== $j"; grep -E "^### \[|success [0-9]|: success|^\| " "$OUT/$j.log" | grep -v "limit=" | cut -c1-200
done
echo "### done t=$(( $(date +%s) - T0 ))s" | tee -a "$LOG"
