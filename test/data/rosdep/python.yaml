# Excerpt of github.com/ros/rosdistro at 8468e88ccd523427f9131e39d2af0938f1c298b2 2026-08-22: rosdep/python.yaml, only the entries for the keys of
# package.xml (scripts/pin_rosdep.py writes it; test/test_rosdep.py reads it).
python3-hypothesis:
  debian:
  - python3-hypothesis
  fedora:
  - python3-hypothesis
  gentoo:
  - dev-python/hypothesis
  ubuntu:
  - python3-hypothesis
python3-matplotlib:
  alpine:
  - py3-matplotlib
  arch:
  - python-matplotlib
  debian:
  - python3-matplotlib
  fedora:
  - python3-matplotlib
  freebsd:
  - math/py-matplotlib
  gentoo:
  - dev-python/matplotlib
  nixos:
  - python3Packages.matplotlib
  openembedded:
  - python3-matplotlib@meta-python
  opensuse:
  - python3-matplotlib
  osx:
    pip:
      depends:
      - pkg-config
      - freetype
      - libpng12-dev
      packages:
      - matplotlib
  rhel:
    '*':
    - python%{python3_pkgversion}-matplotlib
    '7': null
  slackware:
  - python3-matplotlib
  ubuntu:
  - python3-matplotlib
python3-numpy:
  alpine:
  - py3-numpy
  arch:
  - python-numpy
  debian:
  - python3-numpy
  fedora:
  - python3-numpy
  freebsd:
  - math/py-numpy
  gentoo:
  - dev-python/numpy
  nixos:
  - python3Packages.numpy
  openembedded:
  - python3-numpy@openembedded-core
  opensuse:
  - python3-numpy
  rhel:
  - python%{python3_pkgversion}-numpy
  ubuntu:
  - python3-numpy
python3-onnxruntime-pip:
  arch:
    pip:
      packages:
      - onnxruntime
  debian:
    pip:
      packages:
      - onnxruntime
  fedora:
    pip:
      packages:
      - onnxruntime
  osx:
    pip:
      packages:
      - onnxruntime
  ubuntu:
    pip:
      packages:
      - onnxruntime
python3-pytest:
  alpine:
  - py3-pytest
  arch:
  - python-pytest
  debian:
  - python3-pytest
  fedora:
  - python3-pytest
  freebsd:
  - devel/py-pytest
  gentoo:
  - dev-python/pytest
  nixos:
  - python3Packages.pytest
  openembedded:
  - python3-pytest@openembedded-core
  opensuse:
  - python3-pytest
  osx:
    pip:
      packages:
      - pytest
  rhel:
  - python%{python3_pkgversion}-pytest
  ubuntu:
  - python3-pytest
python3-pytest-timeout:
  arch:
  - python-pytest-timeout
  debian:
  - python3-pytest-timeout
  fedora:
  - python3-pytest-timeout
  freebsd:
  - devel/py-pytest-timeout
  gentoo:
  - dev-python/pytest-timeout
  nixos:
  - python3Packages.pytest-timeout
  openembedded:
  - python3-pytest-timeout@meta-python
  opensuse:
  - python3-pytest-timeout
  rhel:
  - python%{python3_pkgversion}-pytest-timeout
  ubuntu:
  - python3-pytest-timeout
python3-rosbags-pip:
  debian:
    pip:
      packages:
      - rosbags
  osx:
    pip:
      packages:
      - rosbags
  ubuntu:
    pip:
      packages:
      - rosbags
python3-scipy:
  arch:
  - python-scipy
  debian:
  - python3-scipy
  fedora:
  - python3-scipy
  freebsd:
  - py37-scipy
  gentoo:
  - sci-libs/scipy
  macports:
  - py37-scipy
  nixos:
  - python3Packages.scipy
  openembedded:
  - python3-scipy@meta-scipy
  opensuse:
  - python3-scipy
  osx:
    pip:
      depends:
      - gfortran
      packages:
      - scipy
  rhel:
  - python%{python3_pkgversion}-scipy
  ubuntu:
  - python3-scipy
python3-torch:
  arch:
  - python-pytorch
  debian:
  - python3-torch
  gentoo:
  - pytorch
  nixos:
  - python3Packages.torch
  opensuse:
  - python3-torch
  osx:
  - pytorch
  ubuntu:
    '*':
    - python3-torch
    bionic: null
    focal: null
python3-tqdm:
  alpine:
  - py3-tqdm
  debian:
  - python3-tqdm
  fedora:
  - python3-tqdm
  nixos:
  - python3Packages.tqdm
  openembedded:
  - python3-tqdm@meta-python
  osx:
    pip:
      packages:
      - tqdm
  rhel:
  - python3-tqdm
  ubuntu:
    '*':
    - python3-tqdm
python3-yaml:
  alpine:
  - py3-yaml
  arch:
  - python-yaml
  debian:
  - python3-yaml
  fedora:
  - python3-PyYAML
  freebsd:
  - devel/py-pyyaml
  gentoo:
  - dev-python/pyyaml
  nixos:
  - python3Packages.pyyaml
  openembedded:
  - python3-pyyaml@openembedded-core
  opensuse:
  - python3-PyYAML
  osx:
    pip:
      packages:
      - pyyaml
  rhel:
  - python%{python3_pkgversion}-yaml
  ubuntu:
  - python3-yaml
python3-yourdfpy-pip:
  '*':
    pip:
      packages:
      - yourdfpy
