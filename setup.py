"""The optional compiled core: built where a C compiler is present; without one the
install goes on and analyzer.core uses its Python twins (`servoshark --version` says which)."""
from setuptools import Extension, setup

setup(ext_modules=[Extension("analyzer._core", ["analyzer/_core.c"], depends=["analyzer/_envelope.h"], optional=True)])
