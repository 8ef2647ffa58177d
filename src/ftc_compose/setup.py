from setuptools import find_packages, setup

package_name = "ftc_compose"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="ftc developers",
    maintainer_email="ftc@example.com",
    description="ftc_compose: several ftc nodes in one process",
    license="Apache-2.0",
    entry_points={"console_scripts": ["ftc_compose = ftc_compose.compose:main"]},
)
