# Issue "MJX ALOHA", what is left after aloha_experts.sh: control-step throughput per task at
# batch 1k / 4k vs MuJoCo C on all cores, with the coarse step (transfer cube, where it is as
# successful) and a lighter solver as extra rows. Each row compiles for ~35 s on an H100.
#   JOB=aloha_throughput bash experiments/gpu/aloha_throughput.sh
JOB=${JOB:-aloha_throughput}; . experiments/gpu/common.sh
COARSE="n_substeps=5;timestep=0.004"
stage 260 thr_cube python -m benchmarks.env_throughput --env=aloha_transfer_cube --batches=1024,4096 --obs_types=state --steps=30 --c_batch=4096 --c_steps=10 --variants="$COARSE,solver_iterations=2;ls_iterations=4"
for t in insertion transport_place; do
  stage 150 thr_$t python -m benchmarks.env_throughput --env=aloha_$t --batches=1024,4096 --obs_types=state --steps=30 --c_batch=4096 --c_steps=10
done
echo "### done t=$(( $(date +%s) - T0 ))s" | tee -a "$LOG"
