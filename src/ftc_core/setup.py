import glob

from setuptools import find_packages, setup

package_name = "ftc_core"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["data/*.urdf"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/data", ["ftc_core/data/puma600.urdf"]),
        # the scenario params files, for `ros2 run ... --params-file $(ros2 pkg prefix
        # ftc_core)/share/ftc_core/config/paper_puma600.yaml` on a native install
        ("share/" + package_name + "/config", sorted(glob.glob("config/*.yaml"))),
        ("share/" + package_name + "/config/campaigns",
         sorted(glob.glob("config/campaigns/*.yaml"))),
    ],
    install_requires=["setuptools", "numpy", "pyyaml"],
    zip_safe=True,
    maintainer="ftc developers",
    maintainer_email="ftc@example.com",
    description="ROS-free core of ftc (model, re-planning, two-phase control, detector).",
    license="Apache-2.0",
    entry_points={"console_scripts": ["ftc_scenario = ftc_core.cli:main",
                                    "ftc_feasibility = ftc_core.feasibility:main",
                                    "ftc_campaign = ftc_core.campaign.cli:main"]},
)
