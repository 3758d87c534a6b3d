# The same environment as pyproject.toml, for conda and Binder users.
name: sma-lab
channels:
  - conda-forge
dependencies:
  - python=3.11
  - numpy>=1.26
  - scipy>=1.11
  - casadi>=3.6
  - python-control>=0.10
  - ipywidgets>=8.1
  - matplotlib>=3.8
  - jupyterlab>=4.1
  - ipykernel>=6.29
  - tqdm>=4.66
  - pyserial>=3.5
  - pytest>=8
  - hypothesis>=6.100
  - nbformat>=5.9
  - nbclient>=0.10
  - ruff>=0.5
  - pytest-xdist>=3.5
  - nbconvert>=7.16
  - numpydoc>=1.7
  - dask>=2024.1
  - distributed>=2024.1
  - pandas>=2.1
  - pyarrow>=14
  - bokeh>=3.1
  - numba>=0.59
  - pip
  - pip:
      - filterpy>=1.4.5
      - nbmake>=1.5
      - playwright>=1.45
      - otter-grader>=7
      - -e .
