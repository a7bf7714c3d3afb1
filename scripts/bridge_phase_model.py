#!/usr/bin/env python3
"""The phase model of two groups bridged by one robot (docs/results.md,
section j): 12 + 12 robots, each pulled by N·ω·κ·(mean − own) towards its
own node's mean (held between the nodes' 50 Hz broadcasts), and a bridge
that takes the freshest of the two nodes' means. Prints the groups' steady
gap and the rate the gap closes at, fitted as `chorus bench zenoh --bridge`
fits it. Pure Python, no dependency: `python3 scripts/bridge_phase_model.py`.
"""
import math, random
# phase model: 12 + 12 robots + bridge; node means at 50 Hz (zero-order hold), bridge takes freshest
w=math.pi; kap=1.0; n=12; dt=0.001
ws=[w/(1+0.004*(2*k/23-1)) for k in range(24)]
ph=[0.0+0.0*random.random() for _ in range(12)]+[1.2 for _ in range(12)]
r=0.6
def mean(phs):
    s=sum(math.sin(p) for p in phs); c=sum(math.cos(p) for p in phs); return complex(c,s)/len(phs)
mA=mB=None; held=None; t=0.0
offA, offB = 0.0, 0.0066
nextA, nextB = offA, offB
mA=(mean(ph[:12]+[r]),13); mB=(mean(ph[12:]+[r]),13); held=("B",mB)
log=[]
while t<7:
    if t>=nextA: mA=(mean(ph[:12]+[r]), 13); nextA+=0.02; held=('A',mA)
    if t>=nextB: mB=(mean(ph[12:]+[r]), 13); nextB+=0.02; held=('B',mB)
    def pull(phi, m):
        M,N=m; x=complex(math.cos(phi),math.sin(phi))
        d=N*w*kap*(M-x)
        # tangential component
        return (d*x.conjugate()).imag
    new=[]
    for i,p in enumerate(ph):
        m = mA if i<12 else mB
        new.append(p+dt*(ws[i]+pull(p,m)))
    r=r+dt*(w+pull(r,held[1]))
    ph=new; t+=dt
    a=math.atan2(sum(math.sin(p) for p in ph[:12]),sum(math.cos(p) for p in ph[:12]))
    b=math.atan2(sum(math.sin(p) for p in ph[12:]),sum(math.cos(p) for p in ph[12:]))
    d=(a-b+math.pi)%(2*math.pi)-math.pi
    log.append((t,d))
ss=sorted(x[1] for x in log if x[0]>5)[len([x for x in log if x[0]>5])//2]
pts=[(t,math.log(abs(d-ss))) for t,d in log if 0.01<abs(d-ss)<0.5]
# fit only monotone first passage
m=len(pts); mt=sum(p[0] for p in pts)/m; my=sum(p[1] for p in pts)/m
rate=-sum((p[0]-mt)*(p[1]-my) for p in pts)/sum((p[0]-mt)**2 for p in pts)
print("steady",ss,"rate",rate)
