"""The `main()` of every node executable: init, build the node, spin until Ctrl-C, clean up."""
from __future__ import annotations

from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


class StartupError(ValueError):
    """A node cannot start with its parameters; spin_node logs it as FATAL and exits 1."""
    reason = 'bad_parameter'


def spin_node(make_node: Callable[[], Node], args=None, fatal: tuple[type[BaseException], ...] = (),
              fatal_what: str = 'cannot start', logger_name: str = 'node',
              on_exit: Callable[[Node], None] | None = None) -> None:
    """rclpy.init(args), spin `make_node()` until SIGINT/SIGTERM, then `on_exit(node)` (if
    given, e.g. finishing a file), destroy the node and shut down.

    A StartupError, or an exception of a type in `fatal` (raised while building or spinning,
    e.g. an unreadable scene file), is logged as FATAL on `logger_name` — "<fatal_what> (<reason>): <error>", the
    reason being the exception's `reason` attribute or its type — and exits with status 1.
    Any other exception propagates, unless the context was already shut down by a signal:
    then rclpy raised it from a handle the shutdown invalidated while the executor was taking
    a message (seen under load here, and upstream: ros/joint_state_publisher#117), and the
    node, asked to stop, has stopped.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (StartupError, *fatal) as e:
        reason = getattr(e, 'reason', type(e).__name__)
        rclpy.logging.get_logger(logger_name).fatal(f'{fatal_what} ({reason}): {e}')
        raise SystemExit(1) from None
    except Exception as e:
        if rclpy.ok():
            raise
        rclpy.logging.get_logger(logger_name).info(f'stopped while taking a message ({type(e).__name__}: {e})')
    finally:
        try:
            if node is not None and on_exit is not None:
                on_exit(node)
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
