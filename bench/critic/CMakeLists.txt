pace_add_bench(bench_critic bench_critic.cpp)
