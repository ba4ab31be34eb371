#include "core/atomic_file.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "core/error.h"

namespace pace {
namespace {

namespace fs = std::filesystem;

fs::path scratch(const std::string& name) {
  fs::path dir = fs::temp_directory_path() / ("pace_test_atomic_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir / name;
}

TEST(AtomicFile, NothingAppearsUntilCommit) {
  fs::path target = scratch("a.txt");
  fs::remove(target);
  {
    AtomicFile file(target.string());
    { std::FILE* f = std::fopen(file.temp_path().c_str(), "w"); std::fputs("x", f); std::fclose(f); }
    EXPECT_FALSE(fs::exists(target));
    file.commit();
  }
  EXPECT_EQ(read_text_file(target.string()), "x");
}

TEST(AtomicFile, AbandonedWriteLeavesTheOldFileAndNoTemporary) {
  fs::path target = scratch("b.txt");
  write_text_file_atomically(target.string(), "old");
  std::string temp;
  {
    AtomicFile file(target.string());
    temp = file.temp_path();
    std::FILE* f = std::fopen(temp.c_str(), "w");
    std::fputs("half", f);
    std::fclose(f);
  }  // no commit: as if an exception unwound the writer
  EXPECT_EQ(read_text_file(target.string()), "old");
  EXPECT_FALSE(fs::exists(temp));
}

TEST(AtomicFile, CreatesParentDirectories) {
  fs::path target = scratch("nested/deeper/c.txt");
  write_text_file_atomically(target.string(), "y");
  EXPECT_EQ(read_text_file(target.string()), "y");
}

TEST(AtomicFile, MissingFileIsAnErrorNamingIt) {
  try {
    read_text_file("/nonexistent/pace.txt");
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "/nonexistent/pace.txt: cannot open file");
  }
}

}  // namespace
}  // namespace pace
