# Timings that must run alone on the card, one group per switch (all on by default):
#   ENV_THR    issue "MJX ALOHA": control steps/s per ALOHA task at batch 1k / 4k vs MuJoCo C on
#              all cores, same run (+ the coarse 5 x 4 ms step for transfer cube)
#   TRAIN_THR  issue "Policy learning": training throughput of ACT state, Diffusion state and ACT
#              image, fp32 vs bf16, and the fraction of the card's bf16 peak
#   EVAL_THR   issue "Decoding strategies": the fused loop's episodes/s vs a host loop (EVAL_ROWS:
#              chosen rows in one process, compiled side by side; else one stage per decoder x sampler)
#   ACCURACY   after the timings: BID on the ACT transfer-cube run of bundle.sh when it is still
#              on this warm machine (z from the prior, weak = its step-WEAK_STEP checkpoint), and
#              temporal ensembling over deterministic predictions when the Push-T export is
#              carried (workdir/gpu/dp_final)
#   JOB=measure bash experiments/gpu/measure.sh        (everything packed into $OUT/measure.tgz)
#   JOB=measure PACK=0 ACCURACY=0 ...: timings only, all in $OUT/measure.log, which a device call cut
#   at its limit still brings back (the archive is made on exit)
JOB=${JOB:-measure}; PACK=${PACK:-1}; . experiments/gpu/common.sh
W=${W:-workdir/gpu}; PEAK=${PEAK:-790}
if [ "${ENV_THR:-1}" = 1 ]; then
  # One process per MJX row, all compiling side by side, then timed one at a time (--barrier).
  # Measured on an H100 host (2026-12-15): the 10 compiles side by side took ~200 s, and a limit
  # of 260 s per process cut the last three in the lock's queue, so each now gets 420 s.
  # MuJoCo C rows beside the batch-1024 rows and each variant; ACT's 2 ms x 10 as a variant
  # where a task's default is coarser; fewer solver iterations as a variant of the cube.
  # Their full output stays in /tmp (the device brings back 8 files); the log gets each row.
  # THR_ONLY="cube1k tp1k": only those rows (names below).
  ACT_STEP="n_substeps=10;timestep=0.002"; THR=/tmp/env_thr; rm -rf $THR; mkdir -p $THR
  ROWS=(
    "cube1k --env=aloha_transfer_cube --batches=1024"
    "cube4k --env=aloha_transfer_cube --batches=4096 --c=false"
    "cube16k --env=aloha_transfer_cube --batches=16384 --c=false"
    "cube_act --env=aloha_transfer_cube --batches= --variants=$ACT_STEP --variant_batch=4096"
    "cube_iter --env=aloha_transfer_cube --batches= --variants=solver_iterations=2;ls_iterations=4 --variant_batch=4096"
    "ins1k --env=aloha_insertion --batches=1024"
    "ins4k --env=aloha_insertion --batches=4096 --c=false"
    "ins_act --env=aloha_insertion --batches= --variants=$ACT_STEP --variant_batch=4096"
    "tp1k --env=aloha_transport_place --batches=1024"
    "tp4k --env=aloha_transport_place --batches=4096 --c=false"
  )
  PICK=(); for r in "${ROWS[@]}"; do set -- $r; [ -z "${THR_ONLY:-}" ] || [[ " $THR_ONLY " == *" $1 "* ]] && PICK+=("$r"); done
  echo "### [env_thr] t=$(( $(date +%s) - T0 ))s: ${#PICK[@]} processes, one MJX row each" | tee -a "$LOG"
  for r in "${PICK[@]}"; do
    set -- $r; name=$1; shift
    XLA_PYTHON_CLIENT_PREALLOCATE=false timeout ${THR_LIMIT:-420} python -m benchmarks.env_throughput --obs_types=state \
      --steps=30 --c_batch=4096 --c_steps=10 --barrier=$THR/barrier:${#PICK[@]} --rows_out=$THR/rows "$@" 2>&1 \
      | tee $THR/$name.txt | grep --line-buffered -E "^  \.\.\.|rror:" | sed -u "s/^/[$name] /" >> "$LOG" &
  done
  wait  # each row is in the log as soon as it is timed, so a cut call still brings it back
  stage 30 env_thr_table python -m benchmarks.env_throughput --collect=$THR/rows
fi
if [ "${EVAL_THR:-1}" = 1 ]; then
  # One stage per decoder x sampler, each under its own limit; every row is printed as it is
  # timed, so a cut stage keeps its finished rows. BID at E = 4096 is 122,880 U-Net samples per
  # denoising step, so its largest E is 1024 (DDIM) / 256 (DDPM 100). Each row compiles its fused
  # and its host loop (30-80 s each on an H200, 2026-12-16: a 130 s stage finished no row, and
  # 300 s gave closed loop E = 256 and 1024), hence the limits. CLOSED_E, CLOSED_DDPM_E, BID_E,
  # BID_DDPM_E: each stage's episode counts (empty: the stage is skipped), so that one device call
  # can take the rows another left: e.g. CLOSED_E=4096 BID_E=1024 BID_DDPM_E= ...
  run_eval() {  # NAME LIMIT EPISODES FLAGS...
    local name=$1 limit=$2 e=$3; shift 3
    [ -n "$e" ] && stage $limit $name python -m benchmarks.eval_throughput --episodes=$e --peak_tflops=$PEAK "$@"
  }
  # EVAL_ROWS=decoder:sampler:E,...: those rows instead, in one process whose programs all
  # compile side by side before the first row is timed (one limit, EVAL_ROWS_LIMIT)
  if [ -n "${EVAL_ROWS:-}" ]; then
    stage ${EVAL_ROWS_LIMIT:-540} eval_rows python -m benchmarks.eval_throughput --rows=$EVAL_ROWS --steps=${EVAL_STEPS:-5} \
      --host_steps=${EVAL_HOST_STEPS:-3} --compile_threads=${COMPILE_THREADS:-12} --peak_tflops=$PEAK
    CLOSED_E= CLOSED_DDPM_E= BID_E= BID_DDPM_E=
  fi
  run_eval eval_closed ${CLOSED_LIMIT:-360} "${CLOSED_E-256,1024,4096}" --decoders=closed_loop --samplers=ddim10 --steps=10
  run_eval eval_closed_ddpm ${CLOSED_DDPM_LIMIT:-300} "${CLOSED_DDPM_E-256,1024}" --decoders=closed_loop --samplers=ddpm100 --steps=5 --host_steps=3
  run_eval eval_bid ${BID_THR_LIMIT:-300} "${BID_E-256,1024}" --decoders=bid --samplers=ddim10 --steps=5 --host_steps=3
  run_eval eval_bid_ddpm ${BID_DDPM_LIMIT:-240} "${BID_DDPM_E-256}" --decoders=bid --samplers=ddpm100 --steps=2 --host_steps=2
fi
[ "${TRAIN_THR:-1}" = 1 ] && stage ${TRAIN_LIMIT:-170} train_throughput python -m benchmarks.train_throughput --models=${TRAIN_MODELS:-act_state,dp_state,act_image} --peak_tflops=$PEAK --calls=5
if [ "${ACCURACY:-1}" = 1 ]; then
  [ -d $W/act_transfer_cube ] && stage ${BID_LIMIT:-200} sweep_act_cube_bid python -m experiments.sweep --policy=$W/act_transfer_cube \
    --weak_step=${WEAK_STEP:-2000} --decoders=bid --noise=0 --episodes=${BID_EPISODES:-200} --batch_size=${BID_EPISODES:-200} \
    --workdir=$OUT/act_transfer_cube_bid
  [ -d $W/dp_final ] && stage 120 sweep_pusht_te0 python -m experiments.sweep --env=pusht --policy=$W/dp_final \
    --decoders=temporal_ensemble:noise_scale=0 --noise=0,1.0 --episodes=1000 --batch_size=1000 --workdir=$OUT/pusht_te0
fi
echo "### done t=$(( $(date +%s) - T0 ))s" | tee -a "$LOG"
