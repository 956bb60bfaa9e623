// The floor of the pipeline's hops on a machine: four processes, three futex hops at 500 Hz,
// at the pipeline's SCHED_FIFO priorities (acquisition 20, registration 20, gate 30, output
// 25), each waiter in FUTEX_WAIT with the stages' 10 ms timeout (docs/realtime.md, "CPU per
// stage at 500 Hz"). Prints each process's run time (/proc/PID/schedstat) per sample.
//
//   cc -O2 -o /tmp/futex-chain services/bench/c/futex-chain.c
//   /tmp/futex-chain SECONDS [CPU]    (CPU: all four pinned to it; root or rtprio for FIFO)
#define _GNU_SOURCE
#include <linux/futex.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <stdatomic.h>
typedef struct { _Atomic uint32_t rung, sleepers; } bell;
static bell *b;
static volatile int *stop;
static void wake(bell *x){ atomic_fetch_add(&x->rung,1); if(atomic_load(&x->sleepers)) syscall(SYS_futex,&x->rung,FUTEX_WAKE,1,0,0,0); }
static void waitb(bell *x, uint32_t *seen){
  for(;;){ uint32_t r=atomic_load(&x->rung); if(r!=*seen){*seen=r;return;}
    struct timespec ts={0,10000000}; atomic_fetch_add(&x->sleepers,1);
    if(atomic_load(&x->rung)==*seen) syscall(SYS_futex,&x->rung,FUTEX_WAIT,*seen,&ts,0,0);
    atomic_fetch_sub(&x->sleepers,1); if(*stop) return; }
}
static void rt(int prio,int cpu){ struct sched_param p={prio}; sched_setscheduler(0,SCHED_FIFO,&p);
  if(cpu>=0){cpu_set_t s;CPU_ZERO(&s);CPU_SET(cpu,&s);sched_setaffinity(0,sizeof s,&s);} }
int main(int argc,char**argv){
  int secs=atoi(argv[1]); int cpu=argc>2?atoi(argv[2]):-1;
  void*m=mmap(0,4096,PROT_READ|PROT_WRITE,MAP_SHARED|MAP_ANONYMOUS,-1,0); b=m; stop=(int*)((char*)m+2048);
  int prio[4]={20,20,30,25}; pid_t pids[4];
  for(int i=1;i<4;i++){ pid_t p=fork(); if(!p){ rt(prio[i],cpu); uint32_t seen=0;
      while(!*stop){ waitb(&b[i-1],&seen); if(i<3) wake(&b[i]); } _exit(0);} pids[i]=p; }
  pids[0]=getpid(); rt(prio[0],cpu);
  usleep(200000);
  long long st[4]; char f[64];
  for(int i=0;i<4;i++){ sprintf(f,"/proc/%d/schedstat",pids[i]); FILE*x=fopen(f,"r"); fscanf(x,"%lld",&st[i]); fclose(x);} 
  struct timespec t; clock_gettime(CLOCK_MONOTONIC,&t); long long n=0, total=(long long)secs*500;
  for(n=0;n<total;n++){ t.tv_nsec+=2000000; if(t.tv_nsec>=1000000000){t.tv_nsec-=1000000000;t.tv_sec++;}
    clock_nanosleep(CLOCK_MONOTONIC,TIMER_ABSTIME,&t,0); wake(&b[0]); }
  const char*nm[4]={"source","hop1","hop2","sink"};
  for(int i=0;i<4;i++){ long long e; sprintf(f,"/proc/%d/schedstat",pids[i]); FILE*x=fopen(f,"r"); fscanf(x,"%lld",&e); fclose(x);
    printf("%s %.3f%% %lldns/sample\n",nm[i],(e-st[i])/(secs*1e7),(e-st[i])/total); }
  *stop=1; for(int i=1;i<4;i++){wake(&b[i-1]);} for(int i=1;i<4;i++) waitpid(pids[i],0,0); return 0;
}
