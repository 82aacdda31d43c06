"""Only the optional C parser lives here; everything else is in pyproject.toml.

`optional=True`: where no C compiler is at hand the install still succeeds, and
`smnet_cli.io.fea.fixed_width` uses its numpy path (the same numbers, slower).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "smnet_cli.io.fea._fixed_width_c",
            ["src/smnet_cli/io/fea/_fixed_width_c.c"],
            optional=True,
        )
    ]
)
