"""Tracking servers that misbehave, for rerun_48.py: python servers_48.py KIND PORT.

hang: answers /health, never the API; drip: sends one byte every 2 s; bytes: answers
with bytes that are not HTTP; nonjson: answers the API with 200 and HTML.
"""

import socket
import sys
import threading
import time


def serve(connection: socket.socket, kind: str) -> None:
    try:
        request = connection.recv(65536).decode("latin1")
        path = request.split(" ")[1] if " " in request else "/"
        if kind == "bytes":
            connection.sendall(b"\x00\x01\x02\x1b[31mgarbage\x07\r\n")
        elif path.startswith("/health"):
            connection.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\nOK")
        elif kind == "hang":
            time.sleep(3600)
        elif kind == "drip":
            connection.sendall(b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n"
                               b"Content-Length: 100000\r\n\r\n")
            while True:
                connection.sendall(b" ")
                time.sleep(2)
        elif kind == "nonjson":
            body = b"<html>hello</html>"
            connection.sendall(b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n"
                               b"Content-Length: %d\r\n\r\n" % len(body) + body)
        connection.close()
    except OSError:
        pass


def main() -> None:
    kind, port = sys.argv[1], int(sys.argv[2])
    listener = socket.socket()
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    listener.bind(("127.0.0.1", port))
    listener.listen(16)
    while True:
        connection, _ = listener.accept()
        threading.Thread(target=serve, args=(connection, kind), daemon=True).start()


if __name__ == "__main__":
    main()
