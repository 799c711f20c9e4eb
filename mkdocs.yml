site_name: dacph
site_description: A MuJoCo benchmark for Data-Assisted Control of port-Hamiltonian systems
repo_name: dacph
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - attr_list
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: info
    unrecognized_links: warn
nav:
  - Home: index.md
  - Using it:
      - Install and quickstart: install.md
      - Environments and keywords: environments.md
      - The command line: cli.md
      - Evaluation protocol: protocol.md
      - Your own method: your-method.md
      - Ray and clusters: ray.md
      - Rerun recordings: rerun.md
      - Task versions: versions.md
  - Tasks:
      - All tasks: tasks/index.md
      - pendulum-v1: tasks/pendulum.md
      - pendulum-hard-v1: tasks/pendulum-hard.md
      - cartpole-v1: tasks/cartpole.md
      - cartpole-hard-v1: tasks/cartpole-hard.md
      - arm2-reach-v1: tasks/arm2-reach.md
      - arm2-track-v1: tasks/arm2-track.md
      - arm2-hard-v1: tasks/arm2-hard.md
      - chain3-reach-v1: tasks/chain3-reach.md
      - chain5-reach-v1: tasks/chain5-reach.md
      - Swing-up: swingup.md
  - Results:
      - Leaderboard and per-seed tables: results.md
      - Reproducing the paper: paper.md
      - Performance: performance.md
  - Design:
      - Layers, mathematics, interfaces: design.md
      - Mutation testing: mutation.md
      - References: references.md
  - Experiment log: log.md
