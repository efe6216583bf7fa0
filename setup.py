from setuptools import find_packages, setup

package_name = "tls_registration"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench", "bench.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        (
            "share/" + package_name + "/config",
            [
                "config/small_interior.yaml",
                "config/large_interior.yaml",
                "config/urban_outdoor.yaml",
                "config/outer_urban.yaml",
                "config/prealignment_defaults.yaml",
            ],
        ),
        ("share/" + package_name + "/launch", ["launch/onboard.launch.py"]),
    ],
    package_data={"tls_registration": ["resources/*.xml", "sim/scenes/*.yaml", "display/static/*"]},
    include_package_data=True,
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="tls_registration developers",
    maintainer_email="tls-registration@example.invalid",
    description="Onboard registration of terrestrial laser scans during acquisition (ROS 2).",
    license="Apache-2.0",
    tests_require=["pytest"],
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "tls-registration = tls_registration.cli:main",
            "scan_ingest = tls_registration.nodes.ingest:main",
            "prealignment = tls_registration.nodes.prealignment:main",
            "icp_registration = tls_registration.nodes.icp:main",
            "block_adjuster = tls_registration.nodes.adjuster:main",
            "mcap_recorder = tls_registration.nodes.recorder:main",
            "bag_player = tls_registration.nodes.player:main",
            "field_display = tls_registration.nodes.display:main",
        ],
    },
)
