# Sourced by the Lift experiments (tools/lift_results, tools/lift_goal) from the repository root.
# Sets $qwm: QWM_BIN, or build/tools/qwm after tools/build (give a copy to keep a long study on one
# binary while the tree is rebuilt). lift_inputs WORLD_MODEL makes what every run reads where it is
# missing: the 200 proficient Lift demos (data/lift_ph.hdf5, of which the runs take the 10-demo
# subset) and the world model at WORLD_MODEL, trained on them with the cpu profile.
if [ -z "${QWM_BIN:-}" ]; then tools/build >/dev/null; fi
qwm=${QWM_BIN:-build/tools/qwm}

lift_inputs() {
  mkdir -p data
  [ -f data/lift_ph.hdf5 ] || "$qwm" collect --task lift --quality ph --episodes 200 --out data/lift_ph.hdf5 2>/dev/null
  [ -f "$1" ] ||
    "$qwm" train-wm --data data/lift_ph.hdf5 --out "$(dirname "$1")" --steps 5000 \
      --config configs/qwm-rlpd/lift.yaml --config configs/profiles/cpu.yaml world_model.eval_every=1000
}
