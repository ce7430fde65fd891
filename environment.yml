# conda env create -f environment.yml && conda activate igrl_edu
# The pip section installs the same pinned versions as `make` (requirements.lock).
name: igrl_edu
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -r requirements.lock
      - -e .
