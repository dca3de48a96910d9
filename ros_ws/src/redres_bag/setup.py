from setuptools import find_packages, setup

package_name = 'redres_bag'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=[
        'setuptools',
        'redres_core',
        'rosbags',
        'mcap',
        'mcap-ros2-support',
        'numpy',
        'PyYAML',
    ],
    python_requires='>=3.10',
    zip_safe=True,
    maintainer='redres maintainers',
    maintainer_email='redres@example.com',
    description=(
        'redres bags: rosbag2 metadata, MCAP writer, the fast reader and its CDR decoder, '
        'repair, the headless bag (no rclpy).'
    ),
    license='Apache-2.0',
)
