agent: expo
name: "a: b #c"
runs_dir: "~"
task: "null"
replay:
  obs_keys: [object, "1.5", "true"]
  offline_ratio: 0.25
expo:
  proposal: base_and_edited
