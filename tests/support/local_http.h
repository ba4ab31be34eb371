#pragma once
// HTTP on 127.0.0.1 for tests of local servers, over plain sockets so that a test can send
// exactly the bytes a hostile client would (any Host, Origin, Content-Type or length): one
// request per connection, the reply read to its end. And a tiny server of one fixed page, for
// a page of another origin in a browser test.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace pace::testing_support {

struct HttpReply {
  int status = 0;  // 0: no reply (connection refused, closed, or timed out)
  std::string head, body;
};

// Sends `request` as it is and reads the reply until the server closes the connection (send
// "Connection: close") or `timeout_s` passes.
inline HttpReply http_exchange(int port, const std::string& request, double timeout_s = 10.0) {
  HttpReply reply;
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return reply;
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    ::close(fd);
    return reply;
  }
  // A server that refuses a request before its body may stop reading: the rest is not sent.
  for (size_t sent = 0; sent < request.size();) {
    const ssize_t n = ::send(fd, request.data() + sent, request.size() - sent, MSG_NOSIGNAL);
    if (n <= 0) break;
    sent += static_cast<size_t>(n);
  }
  std::string text;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < deadline) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 100) <= 0) continue;
    char chunk[65536];
    const ssize_t n = ::recv(fd, chunk, sizeof chunk, 0);
    if (n <= 0) break;
    text.append(chunk, static_cast<size_t>(n));
  }
  ::close(fd);
  const auto end_of_head = text.find("\r\n\r\n");
  if (text.rfind("HTTP/1.", 0) != 0 || end_of_head == std::string::npos) return reply;
  reply.status = std::atoi(text.c_str() + text.find(' ') + 1);
  reply.head = text.substr(0, end_of_head);
  reply.body = text.substr(end_of_head + 4);
  return reply;
}

// A request with `headers` (each "Name: value") and, when `body` is given, its Content-Length.
inline std::string http_request_text(const std::string& method, const std::string& target,
                                     const std::vector<std::string>& headers, const std::string* body = nullptr) {
  std::string text = method + " " + target + " HTTP/1.1\r\n";
  for (const auto& h : headers) text += h + "\r\n";
  if (body) text += "Content-Length: " + std::to_string(body->size()) + "\r\n";
  text += "Connection: close\r\n\r\n";
  if (body) text += *body;
  return text;
}

// A port no one listens on just now (bound, read back, released).
inline int free_local_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof addr;
  if (fd < 0 || ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
    throw std::runtime_error("cannot find a free port");
  }
  ::close(fd);
  return ntohs(addr.sin_port);
}

// A listening socket on 127.0.0.1:`port` (0: any), closed with the object.
class LocalListener {
 public:
  explicit LocalListener(int port = 0) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_port = htons(static_cast<uint16_t>(port));
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof addr;
    if (fd_ < 0 || ::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 || ::listen(fd_, 16) != 0 ||
        ::getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
      throw std::runtime_error("cannot listen on 127.0.0.1:" + std::to_string(port));
    }
    port_ = ntohs(addr.sin_port);
  }
  ~LocalListener() {
    if (fd_ >= 0) ::close(fd_);
  }
  LocalListener(const LocalListener&) = delete;
  LocalListener& operator=(const LocalListener&) = delete;
  int fd() const { return fd_; }
  int port() const { return port_; }

 private:
  int fd_ = -1;
  int port_ = 0;
};

// Serves `html` to every request on 127.0.0.1 (any free port) from a thread, until destroyed.
class OnePageServer {
 public:
  explicit OnePageServer(std::string html) : html_(std::move(html)) {
    thread_ = std::thread([this] { serve(); });
  }
  ~OnePageServer() {
    stop_ = true;
    thread_.join();
  }
  OnePageServer(const OnePageServer&) = delete;
  OnePageServer& operator=(const OnePageServer&) = delete;
  int port() const { return listener_.port(); }

 private:
  void serve() {
    while (!stop_) {
      pollfd p{listener_.fd(), POLLIN, 0};
      if (::poll(&p, 1, 100) <= 0) continue;
      const int client = ::accept(listener_.fd(), nullptr, nullptr);
      if (client < 0) continue;
      // The request's head, then the page; the connection closes with it.
      std::string request;
      char chunk[4096];
      while (request.find("\r\n\r\n") == std::string::npos) {
        pollfd c{client, POLLIN, 0};
        if (::poll(&c, 1, 2000) <= 0) break;
        const ssize_t n = ::recv(client, chunk, sizeof chunk, 0);
        if (n <= 0) break;
        request.append(chunk, static_cast<size_t>(n));
      }
      const std::string reply = "HTTP/1.1 200 OK\r\nContent-Type: text/html; charset=utf-8\r\nContent-Length: " +
                                std::to_string(html_.size()) + "\r\nConnection: close\r\n\r\n" + html_;
      (void)::send(client, reply.data(), reply.size(), MSG_NOSIGNAL);
      ::close(client);
    }
  }

  std::string html_;
  LocalListener listener_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// The port and token of an address "http://127.0.0.1:PORT/?token=TOKEN" in a line a server
// printed; port 0 when the line has none.
struct ServedAddress {
  int port = 0;
  std::string token;
  std::string url;
};
inline ServedAddress served_address(const std::string& line) {
  ServedAddress a;
  const auto at = line.find("http://127.0.0.1:");
  if (at == std::string::npos) return a;
  a.url = line.substr(at, line.find_first_of(" )", at) - at);
  a.port = std::atoi(a.url.c_str() + 17);
  const auto token = a.url.find("?token=");
  if (token != std::string::npos) a.token = a.url.substr(token + 7);
  return a;
}

}  // namespace pace::testing_support
