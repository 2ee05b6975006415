"""A bare rclpy service that echoes its request: the floor of any service round trip.

    python bench/echo_service.py   (serves /bench/echo, type SolvePosture)
"""
import rclpy
from rclpy.executors import ExternalShutdownException

from contact_planning_interfaces.srv import SolvePosture


def main():
    rclpy.init()
    node = rclpy.create_node("bench_echo")

    def echo(request, response):
        response.success = True
        response.result_json = request.problem_json
        return response

    node.create_service(SolvePosture, "/bench/echo", echo)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
