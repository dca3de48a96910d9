from setuptools import find_packages, setup

package_name = 'redres_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'redres_core'],
    python_requires='>=3.10',
    zip_safe=True,
    maintainer='redres maintainers',
    maintainer_email='redres@example.com',
    description='redres ROS glue shared by the nodes: parameters from the schema, '
                'message conversion, QoS, stats, the node main loop.',
    license='Apache-2.0',
)
