# A sweep as GitLab parallel jobs: `parallel: 4` starts 4 jobs, each with
# CI_NODE_INDEX (counted from 1) and CI_NODE_TOTAL; `--shard auto` turns
# them into shard 0/4 .. 3/4. The merge job collects the artifacts.
sweep:
  stage: test
  parallel: 4
  script:
    - sledge-bench sweep campaigns/sweep-product.toml --shard auto --worst 0 --out "results/shard-$CI_NODE_INDEX"
  artifacts:
    paths: [results/]

sweep-merge:
  stage: deploy
  needs: [sweep]
  script:
    - sledge-bench sweep campaigns/sweep-product.toml --merge results/shard-* --out results/merged
  artifacts:
    paths: [results/merged/]
