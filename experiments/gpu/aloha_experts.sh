# Issue "MJX ALOHA": transport-and-place expert on 1000 resets, the three experts with the
# coarse physics step (5 x 4 ms instead of 10 x 2 ms), and control-step throughput per task
# (MJX at 1k / 4k, both physics settings, vs MuJoCo C on all cores).
#   JOB=aloha_experts bash experiments/gpu/aloha_experts.sh
JOB=${JOB:-aloha_experts}; . experiments/gpu/common.sh
COARSE="n_substeps=5;timestep=0.004"
G=${G:-/tmp/g}
stage 150 transport_default python -m experiments.generate_demos --env=aloha_transport_place --num_episodes=1000 --batch_size=1000 --seed=0 --workdir=$G/transport
stage 100 cube_coarse python -m experiments.generate_demos --env=aloha_transfer_cube --num_episodes=1000 --batch_size=1000 --seed=0 --env_config="$COARSE" --workdir=$G/cube_coarse
stage 120 thr_cube python -m benchmarks.env_throughput --env=aloha_transfer_cube --batches=1024,4096 --obs_types=state --steps=30 --c_batch=4096 --c_steps=10 --variants="$COARSE"
stage 100 insertion_coarse python -m experiments.generate_demos --env=aloha_insertion --num_episodes=1000 --batch_size=1000 --seed=0 --env_config="$COARSE" --workdir=$G/insertion_coarse
stage 100 transport_coarse python -m experiments.generate_demos --env=aloha_transport_place --num_episodes=1000 --batch_size=1000 --seed=0 --env_config="$COARSE" --workdir=$G/transport_coarse
for t in insertion transport_place; do
  stage 90 thr_$t python -m benchmarks.env_throughput --env=aloha_$t --batches=1024,4096 --obs_types=state --steps=30 --c_batch=4096 --c_steps=10 --variants="$COARSE"
done
mkdir -p $OUT/summaries; for d in $G/*/; do cp $d/summary.json $OUT/summaries/$(basename $d).json 2>/dev/null; done
echo "### done t=$(( $(date +%s) - T0 ))s" | tee -a "$LOG"
