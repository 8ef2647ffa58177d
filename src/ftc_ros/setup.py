from setuptools import find_packages, setup

package_name = "ftc_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["bag/msg/*/msg/*.msg", "fastdds_profile.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="ftc developers",
    maintainer_email="ftc@example.com",
    description="ftc ROS adapters",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "ftc_demo = ftc_ros.demo:main",
        "ftc_record = ftc_ros.bag.recorder:main",
        "ftc_replay = ftc_ros.bag.replay:replay_main",
        "ftc_report = ftc_ros.bag.report:report_main",
        "ftc_bag = ftc_ros.bag.info:bag_main",
        "ftc_viz = ftc_ros.viz:main",
    ]},
)
