"""tribodyn.ros_nodes: thin rclpy nodes over tribodyn.core."""
