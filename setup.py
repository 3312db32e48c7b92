"""What pyproject.toml cannot say: the top-level ``conf/`` ships inside the package as ``pharmapick/conf``.

Hydra's configs stay at the repository's top level (``python train.py``, ``conf/<group>/<option>.yaml``); an installed
package reads its copy (``pharmapick.resources.config_dir``). The files shipped: ``[tool.setuptools.package-data]``.
"""

from setuptools import find_namespace_packages, setup

# setuptools treats every folder as a package, so conf/'s group folders are listed too (else it warns).
conf = ["pharmapick.conf", *(f"pharmapick.conf.{group}" for group in find_namespace_packages(where="conf"))]
setup(
    packages=[*find_namespace_packages(include=["pharmapick", "pharmapick.*"], exclude=["*.__pycache__"]), *conf],
    package_dir={"pharmapick.conf": "conf"},
)
