# logger_node parameters: the defaults of reach_nnmpc/interfaces.py, but for exclude_topics (test/test_interfaces.py
# checks both). `/**/logger_node:` matches the node in any namespace (docs/ros2.md §1.1).
/**/logger_node:
  ros__parameters:
    output_dir: ""               # bag directory to create; "" = ./bags/reach_nnmpc_<YYYYmmdd-HHMMSS>
    topics: []                   # topics to record; [] = every topic, new ones picked up as they appear
    exclude_topics: [/parameter_events]   # fnmatch patterns never recorded
    split_bytes: 0               # start a new .mcap at this size (0 = never)
    split_seconds: 60.0          # ... or after this much log time (0 = never): a crash touches only the last file
    flush_period_s: 0.5          # longest a message waits in memory: what a hard kill or power cut can lose
    compression: zstd            # zstd | lz4 | none (MCAP chunk compression)
    discovery_period_s: 1.0      # how often to look for new topics
    diagnostics_period_s: 1.0    # /diagnostics period
    queue_depth: 100             # history depth of each subscription
