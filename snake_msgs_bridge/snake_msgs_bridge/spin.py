"""The `main()` of every node executable: init, build the node, spin until Ctrl-C, clean up."""
from __future__ import annotations

from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


def spin_node(make_node: Callable[[], Node], args=None, fatal: tuple[type[BaseException], ...] = (),
              fatal_what: str = 'cannot start', logger_name: str = 'node') -> None:
    """rclpy.init(args), spin `make_node()` until SIGINT/SIGTERM, then destroy it and shut down.

    An exception of a type in `fatal` (raised while building or spinning, e.g. an unreadable
    scene file) is logged as FATAL on `logger_name` — "<fatal_what> (<reason>): <error>", the
    reason being the exception's `reason` attribute or its type — and exits with status 1.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except fatal as e:
        reason = getattr(e, 'reason', type(e).__name__)
        rclpy.logging.get_logger(logger_name).fatal(f'{fatal_what} ({reason}): {e}')
        raise SystemExit(1) from None
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
