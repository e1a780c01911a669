# The documentation site: `mkdocs serve` shows it locally, `mkdocs build` writes it to site/
# (tests/test_docs.py builds it with --strict into a temporary folder).
site_name: rip-gym
site_description: The rotary inverted (Furuta) pendulum of Jung & Wen (2003) as a Gymnasium benchmark
site_url: https://rip-gym.github.io/rip-gym/
repo_url: https://github.com/rip-gym/rip-gym
repo_name: rip-gym/rip-gym
docs_dir: docs
site_dir: site

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  # the Changelog page is CHANGELOG.md of the clone's root, which mkdocs runs in
  - pymdownx.snippets:
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          # read from the sources (griffe), nothing imported
          paths: [.]
          options:
            docstring_style: numpy
            # a module's __all__, or its names without a leading underscore
            filters: public
            show_submodules: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            show_source: false

# Under --strict each of these is an error.
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The environment: environment.md
  - QUBE-Servo 2: qube.md
  - Controllers:
      - Controllers as policies: controllers/index.md
      - NMPC: controllers/nmpc.md
      - ILC: controllers/ilc.md
      - Balancer and energy swing-up: controllers/balancer.md
      - RL baselines: controllers/rl.md
      - Your own policy: controllers/plugins.md
  - Comparison: comparison.md
  - Robustness: robustness.md
  - Reproduction: reproduction.md
  - System identification: identification.md
  - Real rigs: rigs.md
  - Experiments: experiments.md
  - Benchmarks: benchmarks.md
  - Design: design.md
  - API reference:
      - api/index.md
      - The package and its utilities: api/rip_gym.md
      - rip_gym.model: api/model.md
      - rip_gym.sim: api/sim.md
      - rip_gym.envs: api/envs.md
      - rip_gym.envs.render: api/render.md
      - rip_gym.rig: api/rig.md
      - rip_gym.estimation: api/estimation.md
      - rip_gym.policies: api/policies.md
      - rip_gym.evaluation: api/evaluation.md
      - rip_gym.identification: api/identification.md
      - rip_gym.training: api/training.md
      - rip_gym.cli: api/cli.md
      - nmpc: api/nmpc.md
      - ilc: api/ilc.md
  - Changelog: changelog.md
