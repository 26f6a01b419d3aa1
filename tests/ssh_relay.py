"""ssh's ProxyCommand for the `ray up` test: relays stdin/stdout to HOST PORT over TCP. Ray's
cluster launcher always connects to port 22 and offers no port option, only a proxy command;
the test's throwaway sshd listens on a free loopback port instead of taking port 22."""

import socket
import sys
import threading


def _forward_stdin(conn: socket.socket) -> None:
    while data := sys.stdin.buffer.read1(65536):
        conn.sendall(data)
    conn.shutdown(socket.SHUT_WR)


def main(host: str, port: str) -> None:
    conn = socket.create_connection((host, int(port)))
    threading.Thread(target=_forward_stdin, args=(conn,), daemon=True).start()
    while data := conn.recv(65536):
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()


if __name__ == "__main__":
    main(*sys.argv[1:3])
