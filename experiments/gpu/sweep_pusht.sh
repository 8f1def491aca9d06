# Issue "Decoding strategies and BID": every decoder x noise level on Push-T with the Diffusion
# Policy of train_pusht.sh, 1000 episodes per cell. Run train_pusht.sh first on the same warm
# machine, or carry its two exports: `carry: [".whl_lite", "workdir/gpu/dp_final",
# "workdir/gpu/dp_weak"]` with WHL=.whl_lite, made by `python experiments/gpu/lite_wheels.py`
# (the wheels less those a sweep never imports, so that the 64 MiB carry limit holds).
# results.json is rewritten after each cell, so a cut run keeps what it finished; PUSHT_DECODERS sets
# the order (BID costs ~10x a closed-loop decoder: put it early when the lease is short).
# NOISE_MODEL: chunk (default; envs.noise.ChunkNoise, the reference code's) or step (ActionNoise).
#   JOB=sweep_pusht bash experiments/gpu/sweep_pusht.sh
JOB=${JOB:-sweep_pusht}; . experiments/gpu/common.sh
W=${W:-workdir/gpu}; LIMIT=${LIMIT:-560}
stage $LIMIT sweep python -m experiments.sweep --env=pusht --policy=$W/dp_final --weak_policy=$W/dp_weak \
  --decoders=${PUSHT_DECODERS:-open_loop,closed_loop,ema,warmstart,lowvar,temporal_ensemble,bid} --noise=0,1.0,1.5 \
  --noise_model=${NOISE_MODEL:-chunk} --episodes=${EPISODES:-1000} --seeds=1 --batch_size=1000 --workdir=$OUT/bid_pusht_${NOISE_MODEL:-chunk}
echo "### done t=$(( $(date +%s) - T0 ))s" | tee -a "$LOG"
