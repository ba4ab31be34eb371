#pragma once
// A headless Chromium driven over the DevTools protocol for tests of web pages: the browser
// is started with --remote-debugging-pipe, so commands and replies are NUL-terminated JSON
// messages on two pipes (fd 3 in, fd 4 out); no websocket, no port. Clicks and key presses
// go through Input.dispatch*Event, i.e. through the page's real event handlers.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace pace::testing_support {

// Debian's chromium-headless-shell or chromium, or $PACE_CHROMIUM; "" when none is installed.
inline std::string find_chromium() {
  if (const char* env = std::getenv("PACE_CHROMIUM")) return env;
  for (const char* path : {"/usr/bin/chromium-headless-shell", "/usr/bin/chromium"}) {
    if (::access(path, X_OK) == 0) return path;
  }
  return "";
}

// A child process with stdout on a pipe (for servers that print their URL).
struct ChildProcess {
  pid_t pid = -1;
  int stdout_fd = -1;

  static ChildProcess start(const std::vector<std::string>& argv) {
    int out[2];
    if (::pipe(out) != 0) throw std::runtime_error("pipe failed");
    ChildProcess child;
    child.pid = ::fork();
    if (child.pid == 0) {
      ::dup2(out[1], 1);
      ::close(out[0]);
      ::close(out[1]);
      std::vector<char*> args;
      for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      ::execv(args[0], args.data());
      ::_exit(127);
    }
    ::close(out[1]);
    child.stdout_fd = out[0];
    return child;
  }

  // The first line the child prints, or "" after `timeout_s`.
  std::string read_line(double timeout_s) const {
    std::string line;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < deadline) {
      pollfd p{stdout_fd, POLLIN, 0};
      if (::poll(&p, 1, 100) <= 0) continue;
      char c;
      if (::read(stdout_fd, &c, 1) != 1) break;
      if (c == '\n') return line;
      line += c;
    }
    return line;
  }

  // Waits up to `timeout_s` for the child to exit; then ends it by its pid. Returns the exit
  // status, or -1 when it had to be killed.
  int wait_or_kill(double timeout_s) {
    if (pid <= 0) return -1;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    int status = 0;
    while (std::chrono::steady_clock::now() < deadline) {
      if (::waitpid(pid, &status, WNOHANG) == pid) {
        pid = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    ::kill(pid, SIGKILL);
    ::waitpid(pid, &status, 0);
    pid = -1;
    return -1;
  }
  ~ChildProcess() {
    if (pid > 0) wait_or_kill(0);
    if (stdout_fd >= 0) ::close(stdout_fd);
  }
};

class HeadlessBrowser {
 public:
  HeadlessBrowser(const std::string& chromium, const std::filesystem::path& profile_dir) {
    int to_browser[2], from_browser[2];
    if (::pipe(to_browser) != 0 || ::pipe(from_browser) != 0) throw std::runtime_error("pipe failed");
    pid_ = ::fork();
    if (pid_ == 0) {
      // Chromium reads commands on fd 3 and writes replies on fd 4.
      ::dup2(to_browser[0], 3);
      ::dup2(from_browser[1], 4);
      for (int fd : {to_browser[0], to_browser[1], from_browser[0], from_browser[1]}) {
        if (fd > 4) ::close(fd);
      }
      int devnull = ::open("/dev/null", O_WRONLY);
      ::dup2(devnull, 1);
      ::dup2(devnull, 2);
      const std::string profile = "--user-data-dir=" + profile_dir.string();
      std::vector<std::string> argv{chromium,        "--headless",     "--remote-debugging-pipe", "--no-sandbox",
                                    "--disable-gpu", "--no-first-run", "--window-size=1280,800",  profile,
                                    "about:blank"};
      std::vector<char*> args;
      for (auto& a : argv) args.push_back(a.data());
      args.push_back(nullptr);
      ::execv(args[0], args.data());
      ::_exit(127);
    }
    ::close(to_browser[0]);
    ::close(from_browser[1]);
    write_fd_ = to_browser[1];
    read_fd_ = from_browser[0];
  }
  ~HeadlessBrowser() {
    if (pid_ > 0) {
      try {
        call("Browser.close", nlohmann::json::object(), /*session=*/false, 5.0);
      } catch (const std::exception&) {
      }
      int status = 0;
      for (int i = 0; i < 100 && ::waitpid(pid_, &status, WNOHANG) != pid_; ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
      if (::waitpid(pid_, &status, WNOHANG) == 0) {
        ::kill(pid_, SIGKILL);
        ::waitpid(pid_, &status, 0);
      }
    }
    if (write_fd_ >= 0) ::close(write_fd_);
    if (read_fd_ >= 0) ::close(read_fd_);
  }
  HeadlessBrowser(const HeadlessBrowser&) = delete;
  HeadlessBrowser& operator=(const HeadlessBrowser&) = delete;

  // Opens `url` in a new page and attaches to it; later calls with session=true go to it.
  void open(const std::string& url) {
    nlohmann::json target = call("Target.createTarget", {{"url", url}}, false);
    nlohmann::json attached =
        call("Target.attachToTarget", {{"targetId", target.at("targetId")}, {"flatten", true}}, false);
    session_ = attached.at("sessionId").get<std::string>();
  }

  // A command's result; a protocol error or no reply within `timeout_s` throws.
  nlohmann::json call(const std::string& method, const nlohmann::json& params, bool session = true,
                      double timeout_s = 20.0) {
    const int id = ++next_id_;
    nlohmann::json message{{"id", id}, {"method", method}, {"params", params}};
    if (session) message["sessionId"] = session_;
    std::string text = message.dump();
    text.push_back('\0');
    if (::write(write_fd_, text.data(), text.size()) != static_cast<ssize_t>(text.size())) {
      throw std::runtime_error("cannot write to the browser");
    }
    const auto deadline =
        std::chrono::steady_clock::now() +
        std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(timeout_s));
    while (true) {
      nlohmann::json reply = next_message(deadline);
      if (!reply.contains("id") || reply["id"] != id) continue;  // events and other replies
      if (reply.contains("error")) throw std::runtime_error(method + ": " + reply["error"].dump());
      return reply["result"];
    }
  }

  // Evaluates a JavaScript expression in the page and returns its value.
  nlohmann::json evaluate(const std::string& expression) {
    nlohmann::json r = call("Runtime.evaluate", {{"expression", expression}, {"returnByValue", true}});
    if (r.contains("exceptionDetails")) throw std::runtime_error("page threw: " + r["exceptionDetails"].dump());
    return r["result"].value("value", nlohmann::json());
  }

  // Polls `expression` until it is true (JavaScript truthiness via !!) or `timeout_s` passes.
  bool wait_for(const std::string& expression, double timeout_s) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < deadline) {
      if (evaluate("!!(" + expression + ")") == true) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  }

  void click_at(double x, double y) {
    call("Input.dispatchMouseEvent", {{"type", "mouseMoved"}, {"x", x}, {"y", y}});
    for (const char* type : {"mousePressed", "mouseReleased"}) {
      call("Input.dispatchMouseEvent", {{"type", type}, {"x", x}, {"y", y}, {"button", "left"}, {"clickCount", 1}});
    }
  }

  // Clicks the centre of the element that `selector` finds.
  void click(const std::string& selector) {
    nlohmann::json r =
        evaluate("(() => { const r = document.querySelector('" + selector +
                 "').getBoundingClientRect(); return [r.left + r.width / 2, r.top + r.height / 2]; })()");
    click_at(r[0].get<double>(), r[1].get<double>());
  }

  // A key press as a keyboard makes it: key, code and Windows key code (e.g. "ArrowRight",
  // "ArrowRight", 39; "b", "KeyB", 66). Printable keys also carry their text.
  void press(const std::string& key, const std::string& code, int key_code) {
    nlohmann::json down{{"type", "keyDown"}, {"key", key}, {"code", code}, {"windowsVirtualKeyCode", key_code}};
    if (key.size() == 1) down["text"] = key;
    call("Input.dispatchKeyEvent", down);
    call("Input.dispatchKeyEvent",
         {{"type", "keyUp"}, {"key", key}, {"code", code}, {"windowsVirtualKeyCode", key_code}});
  }

  // A PNG of the page (raw bytes).
  std::string screenshot() {
    const std::string b64 = call("Page.captureScreenshot", {{"format", "png"}}).at("data").get<std::string>();
    std::string out;
    int value = 0, bits = -8;
    for (unsigned char c : b64) {
      int d;
      if (c >= 'A' && c <= 'Z')
        d = c - 'A';
      else if (c >= 'a' && c <= 'z')
        d = c - 'a' + 26;
      else if (c >= '0' && c <= '9')
        d = c - '0' + 52;
      else if (c == '+')
        d = 62;
      else if (c == '/')
        d = 63;
      else
        break;  // '=' padding
      value = (value << 6) | d;
      bits += 6;
      if (bits >= 0) {
        out.push_back(static_cast<char>((value >> bits) & 0xFF));
        bits -= 8;
      }
    }
    return out;
  }

 private:
  nlohmann::json next_message(std::chrono::steady_clock::time_point deadline) {
    while (true) {
      const auto nul = buffer_.find('\0');
      if (nul != std::string::npos) {
        std::string text = buffer_.substr(0, nul);
        buffer_.erase(0, nul + 1);
        return nlohmann::json::parse(text);
      }
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) throw std::runtime_error("no reply from the browser in time");
      pollfd p{read_fd_, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) continue;
      char chunk[65536];
      const ssize_t n = ::read(read_fd_, chunk, sizeof chunk);
      if (n <= 0) throw std::runtime_error("the browser closed its pipe");
      buffer_.append(chunk, static_cast<size_t>(n));
    }
  }

  pid_t pid_ = -1;
  int write_fd_ = -1;
  int read_fd_ = -1;
  int next_id_ = 0;
  std::string session_;
  std::string buffer_;
};

}  // namespace pace::testing_support
