-- The acc-simplify harness: Accelerate 1.3's own scalar front end (sharing recovery, then the simplifier)
-- timed on the traversal loop of acc-bvh, whose stack is the nested-tuple `Stack` of app/Structures.hs
-- holding 9-scalar node records. Written for this project to state how the measured binary is built; see
-- README.md beside it (GHC, Accelerate commit, flags). Not compiled by the project, which never needs it.
--
--   acc-simplify kernel FROM TO   the whole traversal (a `while` over the loop body), N = FROM..TO
--   acc-simplify body FROM TO     the loop body alone
--
-- Each line: mode, N, the time and term size of sharing recovery, and the time and size after
-- `simplifyFun`, each forced to normal form before the clock stops.
{-# LANGUAGE DataKinds           #-}
{-# LANGUAGE GADTs               #-}
{-# LANGUAGE RankNTypes          #-}
{-# LANGUAGE ScopedTypeVariables #-}
{-# LANGUAGE TypeApplications    #-}
module Main (main) where

import Control.Exception                              ( evaluate )
import GHC.Clock                                      ( getMonotonicTime )
import System.Environment                             ( getArgs )
import Text.Printf                                    ( printf )

import qualified Data.Array.Accelerate                as A
import qualified Data.Array.Accelerate.AST            as AST
import qualified Data.Array.Accelerate.Trafo.Config   as Config
import qualified Data.Array.Accelerate.Trafo.Sharing  as Sharing
import qualified Data.Array.Accelerate.Trafo.Simplify as Simplify

import Structures                                     -- acc-bvh a92ea00, app/Structures.hs, unchanged
                                                      -- (its `Pile` family exported beside `Stack`)

-- A stacked node: leaf flag, two integers (children, or first triangle and count), box min and max.
type Record = (Bool, Int, Int, Float, Float, Float, Float, Float, Float)

-- Loop state: the stack, the closest distance so far and the triangle that gave it.
type State n = (Stack n Record, Float, Int)

-- A type-level stack size chosen at run time, with what `Elt (Stack n Record)` needs.
data Size where
  Size :: (KnownNat n, A.Elt (Pile n Record)) => NatTerm n -> Size

-- `Pile ('NS n) a` is `(Pile n a, a)`, so each step's `Elt` follows from the one before.
size :: Int -> Size
size 0 = Size ZZ
size k = case size (k - 1) of
  Size n -> Size (SS n)

-- The slab test of a ray (origin o, inverse direction d) against a record's box: entry distance, or a
-- large value for a miss.
entry :: A.Exp (Float, Float, Float) -> A.Exp (Float, Float, Float) -> A.Exp Record -> A.Exp Float
entry o d r =
  let A.T3 ox oy oz             = o
      A.T3 dx dy dz             = d
      A.T9 _ _ _ x0 y0 z0 x1 y1 z1 = r
      slab a b lo hi            = let t0 = (lo - a) * b; t1 = (hi - a) * b in A.T2 (A.min t0 t1) (A.max t0 t1)
      A.T2 nx fx                = slab ox dx x0 x1
      A.T2 ny fy                = slab oy dy y0 y1
      A.T2 nz fz                = slab oz dz z0 z1
      near                      = A.max nx (A.max ny nz)
      far                       = A.min fx (A.min fy fz)
  in A.cond (near A.<= far A.&& far A.>= 0) near 1.0e30

-- One iteration of the traversal: pop a record; a leaf in reach gives a candidate hit (its distance a
-- function of the record, standing in for the triangle test); an internal node pushes both children that
-- are hit, the farther first. Children are derived from the record (the real kernel reads them from the
-- node array), so the function is closed and the conversion sees only scalar code.
step :: forall n. (KnownNat n, A.Elt (Pile n Record))
     => A.Exp (Float, Float, Float) -> A.Exp (Float, Float, Float) -> A.Exp (State n) -> A.Exp (State n)
step o d st =
  let A.T3 s closest hit          = st
      A.T2 r s1                   = stackPop s
      A.T9 leaf a b x0 y0 z0 x1 y1 z1 = r
      mid u v                     = (u + v) / 2
      left                        = A.T9 (a A.> 8) (2 * a) (2 * a + 1) x0 y0 z0 (mid x0 x1) y1 z1
      right                       = A.T9 (b A.> 8) (2 * b) (2 * b + 1) (mid x0 x1) y0 z0 x1 y1 z1
      tl                          = entry o d left
      tr                          = entry o d right
      near                        = A.cond (tl A.<= tr) left right
      far                         = A.cond (tl A.<= tr) right left
      tNear                       = A.min tl tr
      tFar                        = A.max tl tr
      s2                          = A.cond (tFar A.< closest) (stackPush s1 far) s1
      s3                          = A.cond (tNear A.< closest) (stackPush s2 near) s2
      tHit                        = entry o d r + A.fromIntegral b
      inReach                     = entry o d r A.< closest
  in A.cond (leaf A.&& inReach A.&& tHit A.< closest)
       (A.T3 s1 tHit a)
       (A.cond (A.not leaf A.&& inReach) (A.T3 s3 closest hit) (A.T3 s1 closest hit))

-- The whole traversal from a ray to the closest hit's distance and triangle.
kernel :: forall n. (KnownNat n, A.Elt (Pile n Record))
       => NatTerm n -> A.Exp ((Float, Float, Float), (Float, Float, Float)) -> A.Exp (Float, Int)
kernel _ ray =
  let A.T2 o d = ray
      root     = A.T9 A.False_ 1 2 0 0 0 1 1 1 :: A.Exp Record
      start    = A.T3 (stackPush emptyStack root) 1.0e30 (-1) :: A.Exp (State n)
      A.T3 _ t h = A.while (\st -> let A.T3 s _ _ = st in A.not (stackIsEmpty s)) (step o d) start
  in A.T2 t h

-- Nodes of a converted term, every constructor one.
nodes :: AST.OpenFun env aenv f -> Int
nodes (AST.Lam _ f) = 1 + nodes f
nodes (AST.Body e)  = 1 + expNodes e

expNodes :: AST.OpenExp env aenv t -> Int
expNodes e = 1 + case e of
  AST.Let _ a b          -> expNodes a + expNodes b
  AST.Pair a b           -> expNodes a + expNodes b
  AST.VecPack _ a        -> expNodes a
  AST.VecUnpack _ a      -> expNodes a
  AST.IndexSlice _ a b   -> expNodes a + expNodes b
  AST.IndexFull _ a b    -> expNodes a + expNodes b
  AST.ToIndex _ a b      -> expNodes a + expNodes b
  AST.FromIndex _ a b    -> expNodes a + expNodes b
  AST.Case a xs m        -> expNodes a + sum (map (expNodes . snd) xs) + maybe 0 expNodes m
  AST.Cond a b c         -> expNodes a + expNodes b + expNodes c
  AST.While p f x        -> nodes p + nodes f + expNodes x
  AST.PrimApp _ a        -> expNodes a
  AST.Index _ a          -> expNodes a
  AST.LinearIndex _ a    -> expNodes a
  AST.ShapeSize _ a      -> expNodes a
  AST.Foreign _ _ f a    -> nodes f + expNodes a
  AST.Coerce _ _ a       -> expNodes a
  _                      -> 0

-- Times one conversion and one simplification, each forced by counting the term's nodes.
measure :: String -> Int -> AST.Fun () f -> IO ()
measure mode n converted = do
  t0 <- getMonotonicTime
  s0 <- evaluate (nodes converted)
  t1 <- getMonotonicTime
  s1 <- evaluate (nodes (Simplify.simplifyFun converted))
  t2 <- getMonotonicTime
  printf "%-8s N=%2d sharing %.4fs size %7d | simplify %.4fs size %7d\n" mode n (t1 - t0) s0 (t2 - t1) s1

-- The loop body alone, at the stack size `n`.
body :: forall n. (KnownNat n, A.Elt (Pile n Record))
     => NatTerm n -> A.Exp (Float, Float, Float) -> A.Exp (Float, Float, Float) -> A.Exp (State n)
     -> A.Exp (State n)
body _ = step

main :: IO ()
main = do
  [mode, from, to] <- getArgs
  -- Accelerate's scalar front end with its default options: sharing recovery of scalar code on.
  let convert f = Sharing.convertFunWith Config.defaultOptions f
  mapM_ (\n -> case size n of
           Size nn -> case mode of
             "kernel" -> measure mode n (convert (kernel nn))
             "body"   -> measure mode n (convert (body nn))
             _        -> error ("unknown mode " ++ mode))
        [read from .. read to :: Int]
