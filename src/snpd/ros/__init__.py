"""ROS 2 nodes around the snpd core: the only package that imports rclpy or ROS message types.

Nodes (one module each, ``python -m snpd.ros.<node>``): ``formation_controller``, ``leader_driver``,
``twin``, ``localizer``, ``recorder``. :mod:`snpd.ros.bringup` starts a graph of them as separate
processes, :mod:`snpd.ros.analyze` turns a recording into the figures of ``snpd reproduce``.
The modules ``settings``, ``safety``, ``images``, ``state_layout`` and ``analyze`` do not need rclpy.
"""
