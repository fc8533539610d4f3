seed: 8
device: cpu
task: potholes
generations: 40
grid: 16
voxel_size: 0.04
vae_checkpoint: shipped
episode_seconds: 4.0
voxel_samples: 512
policy_preset: reduced-4
policy:
  expert_count: 4
  expert:
    encoder:
      voxel_mlp_widths:
      - 16
      voxel_pooling: sparse
      unet_channels:
      - 64
      - 128
      grid_cells: 64
      grid_half_width: 0.384
      unet_dtype: float32
      sparse_position_input: true
      graph_widths:
      - 28
      - 60
      - 60
    head_widths:
    - 28
    action_count: 5
  critic:
    encoder:
      voxel_mlp_widths:
      - 16
      voxel_pooling: sparse
      unet_channels:
      - 64
      - 128
      grid_cells: 64
      grid_half_width: 0.384
      unet_dtype: float32
      sparse_position_input: true
      graph_widths:
      - 60
      - 120
      - 120
    head_widths:
    - 60
  mixture_form: per_joint
ppo:
  clip_ratio: 0.2
  actor_lr: 6.0e-05
  critic_lr: 6.0e-05
  weight_decay: 0.01
  gamma: 0.9
  gae_lambda: null
  entropy_weight: 0.01
  value_weight: 1.0
  diversity_weight: 0.01
  normalize_advantages: true
  max_grad_norm: 4.0
  learning_epochs: 3
  batch_size: 64
  steps_per_epoch: 10
  micro_batch_size: null
  seed: 2711805342663213995
evo:
  population_size: 16
  elite_count: 4
  sigma0: 1.0
  bound_stds: 6.0
  fitness_signal: peak
fitness:
  task: potholes
  voxel_size: 0.04
  reward_floor: -0.1
  still_threshold: 0.001
  still_penalty: -10.0
  still_measure: displacement
  low_height: 0.05
  upright_fitness: continuous
  upright_scale: 0.25
sim:
  voxel_size: 0.04
  youngs_modulus: 30000.0
  soft_density: 800.0
  bone_density: 1500.0
  damping_ratio: 0.1
  tissue_damping: 10.0
  gravity: -9.81
  terrain: potholes
  pothole_cell: 0.1
  pothole_depth: 0.1
  pothole_field: 10.0
  static_friction: 1.0
  dynamic_friction: 0.8
  contact_stiffness_factor: 2.0
  contact_damping_ratio: 0.5
  torque_limit: null
  joint_target_ke: 10.0
  joint_target_kd: 0.1
  joint_limit_ke: 2000.0
  joint_limit_kd: 0.05
  joint_armature: 0.0001
  control_hz: 10.0
  dt: null
  dt_safety: 0.5
  mass_matrix_interval: null
  mass_matrix_max_age: 0.001
  block_mass_product: true
  momentum_projection: true
  start_gap: 0.001
  low_height: 0.05
  spring_evaluation: auto
  wrench_chunk: 64
  wrench_group: 32
  wrench_threads: 1
  fault_max_speed: 50.0
  fault_max_distance: 50.0
demo:
  name: null
  predesign: false
  prior_count: 128
  pretrained_expert: null
  alpha: 2.0
record:
  best_rollout: true
  frame_every: 1
torch_threads: 1
cuda_graphs: true
deterministic: false
min_valid_fraction: 0.5
