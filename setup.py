"""legrepurpose: informed repurposing of compliant quadruped legs for force-based tasks."""

from setuptools import find_packages, setup

setup(
    name="legrepurpose",
    version="0.1.0",
    description="Which front/rear legs for a new force-based task: PyBullet + TorchRL reproduction of "
    "'Informed Repurposing of Quadruped Legs for New Tasks'",
    packages=find_packages(include=["legrepurpose", "legrepurpose.*"]),
    package_data={"legrepurpose": ["data/reference/*", "data/shipped/*"]},
    zip_safe=False,
    python_requires=">=3.11,<3.12",
    install_requires=[
        "torch==2.13.0",
        "pybullet==3.2.7",
        "torchrl==0.15.0",
        "tensordict==0.15.7",
        "numpy>=1.26,<3",
        "scipy>=1.11",
        "matplotlib>=3.8",
        "pyserial==3.5",
        "pyyaml>=6",
        "tqdm>=4.66",
        "pillow>=10",
    ],
    extras_require={
        "dev": ["pytest>=8", "ruff>=0.6", "yourdfpy>=0.0.56"],
        "ray": ["ray==2.61.0"],
    },
    entry_points={"console_scripts": ["legrepurpose=legrepurpose.cli:main"]},
)
