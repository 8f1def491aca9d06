# Issue "Policy learning": Diffusion Policy on Push-T state, trained within one device call and
# evaluated on 1000 episodes; the final (EMA) weights and an early checkpoint (BID's weak policy)
# come back exported, split into 15 MB parts: `cat dp_*.tar.part* | tar x`.
#   JOB=train_pusht bash experiments/gpu/train_pusht.sh
JOB=${JOB:-train_pusht}; . experiments/gpu/common.sh
W=${W:-workdir/gpu}; SECONDS_TRAIN=${SECONDS_TRAIN:-300}; WEAK_STEP=${WEAK_STEP:-4000}
stage 90 demos_pusht python -m experiments.generate_demos --env=pusht --num_episodes=1000 --batch_size=1000 --seed=0 --workdir=$W/demos_pusht
stage $((SECONDS_TRAIN + 200)) train_dp python -m experiments.train --config=experiments/configs/pusht_diffusion.py \
  --config.dataset=$W/demos_pusht --workdir=$W/dp --progress=false \
  --config.policy.down_dims="(64,128,256)" --config.train.num_steps=40000 --config.train.max_seconds=$SECONDS_TRAIN \
  --config.train.steps_per_call=50 --config.train.log_every=1000 --config.train.ckpt_every=2000 --config.train.keep=30 \
  --config.eval.episodes=1000 --config.eval.batch_size=1000
stage 60 export python -m experiments.export --workdir=$W/dp --out=$W/dp_final
stage 60 export_weak python -m experiments.export --workdir=$W/dp --step=$WEAK_STEP --out=$W/dp_weak
stage 90 eval_weak python -m experiments.evaluate --workdir=$W/dp_weak --episodes=1000 --batch_size=1000
cp $W/dp/metrics.jsonl $W/dp/eval.json $OUT/ 2>/dev/null
# the parts go beside a packing job's archive (common.sh: BIG_OUT), not into it
(cd $W && tar cf - dp_final dp_weak | split -b 15M - ${BIG_OUT:-$OUT}/dp_export.tar.part)
ls -la $OUT ${BIG_OUT:-} | tee -a "$LOG"
echo "### done t=$(( $(date +%s) - T0 ))s" | tee -a "$LOG"
