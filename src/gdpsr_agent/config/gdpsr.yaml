# Default parameters of the gdpsr nodes (one file, one section per node name;
# "/**/" matches the node in any namespace), as read by
# scripts/launch and `--ros-args --params-file`. Every parameter is declared, described and
# validated by its node; see `scripts/run <pkg> <node> --ros-args -p name:=value`.
# autostart (every node): configure and activate at start-up; the launch file sets it after
# this file (its autostart argument).
/**/gdpsr_env:
  ros__parameters:
    # world (gw25): builtin (gw25, gw47, tiger) or a .map / .pomdp path; left to the
    # launch file's world argument (a world set here wins over that argument).
    max_steps: 11        # step limit of an episode
    success_prob: 0.8    # gridworld move success probability
    goal: [-1, -1]       # [row, col]; [-1, -1] = the map's G
    seed: 0
    visualize: false     # env/map, env/markers, env/pose for RViz/Foxglove
    clock_step: 0.1      # simulated seconds per step on /clock (publish_clock; the launch
                         # file sets publish_clock with use_sim_time)
    autostart: true      # lifecycle: configure + activate at start-up (false: unconfigured)

/**/gdpsr_agent:
  ros__parameters:
    # preset: default | paper (the learner: suffix model + value iteration | the paper's
    # TPSR + FQI) is left to the launch file's preset argument (one set here wins over it).
    learner: ""          # another learner: a kind or module:Class (empty: the preset's)
    mode: adaptive       # adaptive (goal-directed) | regular (uniform random baseline)
    # epsilon (exploration) and first_batch (trajectories before the first iteration) are
    # the preset's unless set here: 0.1 and 10 (default), 0.2 and 100 (paper).
    batch: 10            # trajectories per later iteration
    gamma: 0.95          # discount (both learners)
    # suffix learner (preset default)
    max_depth: 3         # longest context, in tokens
    min_count: 1         # times a context is seen before it is a state
    smoothing: 4.0       # weight of the shorter context
    sticky: true         # ties broken towards the previous action
    bonus: 0.0           # count-based exploration bonus
    timed: false         # step-stamped contexts
    # predictive-state learner (learner psr)
    psr_rank: 0          # dimension of the state (0: chosen by held-out likelihood)
    psr_max_depth: 16    # longest history counted, in tokens
    psr_smoothing: 4.0   # weight of a history's shorter suffix in its predictions
    psr_tests: 200       # longer tests: the most frequent continuations
    psr_max_test: 10     # longest test, in action-outcome pairs
    psr_points: 300      # most states the point-based backups run on
    psr_explore: psr     # behaviour on the PSR's values (psr), a bootstrap replicate's
                         # (bootstrap), a suffix model's (suffix), or the PSR's where the
                         # data has been and the suffix model's beyond (novelty)
    psr_replicates: 4    # bootstrap replicates counted beside (explore: bootstrap)
    psr_refit_growth: 0.1  # re-estimate once the data has grown by this fraction
    psr_refine_steps: 0  # likelihood steps from the spectral estimate (0: none)
    psr_refine_rate: 0.0001  # their Adam step size
    # paper's learner (preset paper)
    max_history: 6       # L_H
    max_test: 4          # L_T
    rank: 3              # TPSR dimension k
    estimator: product   # product (non-blind) | ratio
    forgetting: 1.0      # lambda in (0, 1]
    svd_update: brand    # brand (incremental, the paper's) | recompute (exact)
    fqi_iterations: 100
    n_estimators: 25     # M
    min_samples_split: 15  # n_min
    fqi_mode: frozen     # frozen | refit
    fqi_tol: 0.0001     # FQI early-stopping tolerance (0: run every iteration)
    grow_iterations: 10
    eval_every: 50       # greedy evaluation round every this many trajectories (0: never)
    eval_episodes: 100
    max_trajectories: 0  # 0: learn until stopped
    step_timeout: 5.0
    checkpoint_dir: ""   # "" = no automatic checkpoints and no recording
    checkpoint_period: 10.0  # s between automatic checkpoints (0: every iteration)
    load_checkpoint: ""  # checkpoint prefix to resume from at start-up
    bag_path: ""         # "" = <checkpoint_dir>/bag; "off" = no recording
    load_bag: ""         # bag folder to resume from at start-up
    resume: false        # resume from <checkpoint_dir>'s checkpoint and bag
    sync_learning: false # true: wait between episodes for each due relearn (simulated worlds)
    learning_share: 0.5  # largest share of the time the learning thread takes (sync_learning false)
    publish_markers: false  # agent/markers for RViz/Foxglove (needs the env's visualize)
    seed: 0
    autostart: true      # lifecycle: configure + activate at start-up (false: unconfigured)

/**/gdpsr_policy_runner:
  ros__parameters:
    episodes: 100
    exit_when_done: false
    step_timeout: 5.0
    autostart: true      # lifecycle: configure + activate at start-up (false: unconfigured)
