# Timings that must run alone on the card (issues "Policy learning" and "Decoding strategies"):
# training throughput (ACT state, Diffusion state, ACT image; fp32 vs bf16) and the fused
# evaluation loop's episodes/s against a host loop. Then, when the ACT run of bundle.sh is still
# on this warm machine, BID on transfer cube (accuracy, after the timings), and when the Push-T
# export is carried (workdir/gpu/dp_final), temporal ensembling over deterministic predictions.
#   JOB=measure bash experiments/gpu/measure.sh
JOB=${JOB:-measure}; . experiments/gpu/common.sh
W=${W:-workdir/gpu}; PEAK=${PEAK:-790}
stage 170 train_throughput python -m benchmarks.train_throughput --models=act_state,dp_state,act_image --peak_tflops=$PEAK --calls=5
stage 100 eval_closed python -m benchmarks.eval_throughput --decoders=closed_loop --episodes=1024,4096 --samplers=ddim10 --steps=10 --peak_tflops=$PEAK
stage 100 eval_bid python -m benchmarks.eval_throughput --decoders=bid --episodes=256,1024 --samplers=ddim10 --steps=5 --host_steps=3 --peak_tflops=$PEAK
[ -d $W/act_transfer_cube ] && stage ${BID_LIMIT:-200} sweep_act_cube_bid python -m experiments.sweep --policy=$W/act_transfer_cube \
  --weak_step=${WEAK_STEP:-2000} --decoders=bid --noise=0 --episodes=${BID_EPISODES:-200} --batch_size=${BID_EPISODES:-200} \
  --workdir=$OUT/act_transfer_cube_bid
[ -d $W/dp_final ] && stage 120 sweep_pusht_te0 python -m experiments.sweep --env=pusht --policy=$W/dp_final \
  --decoders=temporal_ensemble:noise_scale=0 --noise=0,1.0 --episodes=1000 --batch_size=1000 --workdir=$OUT/pusht_te0
echo "### done t=$(( $(date +%s) - T0 ))s" | tee -a "$LOG"
